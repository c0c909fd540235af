"""Volumes to multilayer stacks (DESIGN section 6)."""
