"""Baseline policies trained, saved and run like VQ-BeT: BC, BeT (and diffusion)."""
