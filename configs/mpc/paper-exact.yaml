# The paper's plain NMPC (Huang & Panagou 2017) without the decision layer of SPEC §9: the
# configs/mpc/paper.yaml controller as it was before issue 20 (the gap is whatever the 1.6 s
# optimisation settles on; no fail-safe verifier; targets read from the observation), kept for
# reproduction: `--policy mpc:paper-exact`. Every other field is paper.yaml's default.
decision: false
tracker: false
