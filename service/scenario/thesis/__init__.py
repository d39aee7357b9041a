"""Figure and metric functions that reproduce the thesis's experiments (one module per chapter)."""
