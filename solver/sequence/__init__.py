"""Pose sequences: per-frame transfer with warm starts and pinned feet, the filter, and their measures."""
