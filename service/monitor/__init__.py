"""The Rerun monitor process of a cell."""
