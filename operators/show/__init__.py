"""Seeing and shipping a bake: viewport and render display, error views, the
convergence plot, export-ready colours, and Clear."""
