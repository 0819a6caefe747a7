"""Peers: our solver beside the soft-body solvers a user could pick instead."""
