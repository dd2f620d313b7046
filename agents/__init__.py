"""Policies for merge_env. Every agent honours SB3's ``predict`` contract (agents.base)."""
