"""The minimisation: the rigid pose step, the iteration of one pose, and its last step (penetrations out)."""
