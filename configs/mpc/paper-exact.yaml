# The paper's plain NMPC (Huang & Panagou 2017) without the decision layer of docs/model.md §9:
# the gap is whatever the 1.6 s optimisation settles on, no fail-safe verifier, targets read
# from the observation. Kept under this name for reproduction (`--policy mpc:paper-exact`); it
# is also today's default `mpc` (configs/mpc/paper.yaml), until `mpc:safe` meets its bar.
# Every other field is paper.yaml's default.
decision: false
tracker: false
