"""Hierarchical radiosity with clustering: the tree, its links, and the transfer over them."""
