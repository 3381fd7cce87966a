"""The radiosity solver: plain arrays in, arrays and a history out. No bpy here."""
from .options import METHODS, Progress, Result, SolveOptions
from .scene import AreaLight, PointLight, SceneArrays, SceneError, SpotLight, SunLight
from .solve import Solver, solve

__all__ = ["METHODS", "Progress", "Result", "SolveOptions", "SceneArrays", "SceneError",
           "PointLight", "SpotLight", "SunLight", "AreaLight", "Solver", "solve"]
