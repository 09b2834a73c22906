"""Command-line interface (``blockgraph``)."""
