"""Speed and memory measurements of policy models (`vqbet benchmark`)."""
