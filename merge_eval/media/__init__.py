"""Figures and videos of episodes: plots (matplotlib), video (frames to a file) and artifacts
(an episode run again and drawn)."""
