"""Robustness: what the node's inputs do with bytes and values they should not get."""
