"""The scan pipeline: volume -> rod table, one module per stage."""
