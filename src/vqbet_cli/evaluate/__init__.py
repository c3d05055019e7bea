"""Evaluation: closed-loop rollouts of a policy and their metrics."""
