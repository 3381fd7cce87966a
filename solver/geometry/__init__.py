"""Geometry: the elements the solver works on, the occlusion mesh and the Embree visibility."""
