"""Haptics: the force a haptic device is given between frames, against a reference."""
