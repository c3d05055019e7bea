"""`vqbet ablate`: variants of a run trained and evaluated side by side."""
