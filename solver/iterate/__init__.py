"""Iteration: the row protocol, the methods (shooting, gathering, interleaving), sweeps, error measures."""
