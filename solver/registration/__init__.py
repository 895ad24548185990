"""A target of another topology than the source's: the template fitted to it, turned back to the source's rest
pose, refused when it does not fit, and the result carried back onto the target's own mesh."""
