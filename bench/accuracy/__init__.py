"""Accuracy: the elastic body, the cut surface and the occlusion weights against references."""
