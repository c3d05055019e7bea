"""Collecting demonstrations by running an environment's expert (`vqbet data collect`).

Rollout work, beside evaluation: it drives environments, experts and (with `--takeover`)
trained policies, and writes what they did through `data/`'s episode store.
"""
