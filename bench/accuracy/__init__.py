"""Accuracy: the elastic body (whole and cut), the cut surface and the occlusion weights against
references, and the sources of the elastic body's error."""
