"""vqbet: behaviour generation with latent actions (VQ-BeT)."""

__version__ = "0.1.0"
