"""The plain arrays the solver takes, validated once.

Units: lengths in scene units (any scale), emission as exitance in W/m^2 per
colour channel (Cycles' Emission Strength S gives exitance pi*S), reflectance in
[0, 1). Nothing here knows about Blender.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class SceneError(ValueError):
    """Input the solver cannot work with; the message says what and where."""


@dataclass
class PointLight:
    position: np.ndarray          # (3,)
    power: np.ndarray             # (3,) watts per channel; intensity = P / (4 pi) W/sr
    radius: float = 0.0           # soft size; visibility uses the centre


@dataclass
class SpotLight:
    position: np.ndarray          # (3,)
    direction: np.ndarray         # (3,) unit, where the cone points
    power: np.ndarray             # (3,) watts as if it were a point light
    spot_size: float              # full cone angle, radians
    spot_blend: float = 0.0       # 0..1, Blender's smoothstep of the edge
    radius: float = 0.0


@dataclass
class SunLight:
    direction: np.ndarray         # (3,) unit, the way the light travels
    irradiance: np.ndarray        # (3,) W/m^2 on a surface facing the sun


@dataclass
class AreaLight:
    polygon: np.ndarray           # (m,3) world space, counter-clockwise seen from the lit side
    power: np.ndarray             # (3,) watts; radiance = P / (A pi), one-sided


@dataclass
class SceneArrays:
    """Triangles in world space grouped into faces; materials are per face.

    A face is a planar polygon (a Blender polygon, already triangulated). The
    solver subdivides faces into elements; `tri_face` says which face each
    triangle belongs to.
    """
    vertices: np.ndarray                  # (V,3) float
    triangles: np.ndarray                 # (T,3) int
    tri_face: np.ndarray                  # (T,) int in [0, F)
    face_reflectance: np.ndarray          # (F,3) in [0,1)
    face_emission: np.ndarray             # (F,3) exitance, >= 0
    face_two_sided: np.ndarray | None = None  # (F,) bool: back side gets elements too
    face_receiver: np.ndarray | None = None   # (F,) bool: False = shadow caster only
    lights: list = field(default_factory=list)
    warnings: list = field(default_factory=list)

    @property
    def n_faces(self) -> int:
        return len(self.face_reflectance)

    def validated(self) -> "SceneArrays":
        """Return a copy with canonical dtypes, or raise SceneError."""
        V = np.ascontiguousarray(self.vertices, dtype=np.float64)
        T = np.ascontiguousarray(self.triangles, dtype=np.int64)
        tf = np.ascontiguousarray(self.tri_face, dtype=np.int64)
        rho = np.ascontiguousarray(self.face_reflectance, dtype=np.float64)
        em = np.ascontiguousarray(self.face_emission, dtype=np.float64)
        if V.ndim != 2 or V.shape[1] != 3:
            raise SceneError(f"vertices must have shape (V,3), got {V.shape}")
        if T.ndim != 2 or T.shape[1] != 3:
            raise SceneError(f"triangles must have shape (T,3), got {T.shape}")
        if len(T) == 0:
            raise SceneError("the scene has no triangles")
        if tf.shape != (len(T),):
            raise SceneError(f"tri_face must have shape ({len(T)},), got {tf.shape}")
        F = len(rho)
        if rho.shape != (F, 3) or em.shape != (F, 3):
            raise SceneError("face_reflectance and face_emission must both have shape (F,3)")
        if T.min() < 0 or T.max() >= len(V):
            raise SceneError("a triangle refers to a vertex that does not exist")
        if tf.min() < 0 or tf.max() >= F:
            raise SceneError("a triangle refers to a face that does not exist")
        if not np.all(np.isfinite(V)):
            raise SceneError("vertices contain NaN or infinity")
        if not (np.all(np.isfinite(rho)) and np.all(np.isfinite(em))):
            raise SceneError("reflectance or emission contains NaN or infinity")
        if rho.min() < 0 or rho.max() >= 1:
            raise SceneError(f"reflectance must lie in [0, 1), got range [{rho.min()}, {rho.max()}]")
        if em.min() < 0:
            raise SceneError("emission must be non-negative")
        two = np.zeros(F, bool) if self.face_two_sided is None else np.asarray(self.face_two_sided, bool)
        rec = np.ones(F, bool) if self.face_receiver is None else np.asarray(self.face_receiver, bool)
        if two.shape != (F,) or rec.shape != (F,):
            raise SceneError("face_two_sided and face_receiver must have shape (F,)")
        lights = []
        for light in self.lights:
            if not isinstance(light, (PointLight, SpotLight, SunLight, AreaLight)):
                raise SceneError(f"unknown light type {type(light).__name__}")
            lights.append(light)
        return SceneArrays(V, T, tf, rho, em, two, rec, lights, list(self.warnings))

    def has_light(self) -> bool:
        rec = np.ones(self.n_faces, bool) if self.face_receiver is None else self.face_receiver
        powers = []
        for light in self.lights:
            p = light.irradiance if isinstance(light, SunLight) else light.power
            powers.append(np.max(p))
        return bool(np.any(np.asarray(self.face_emission)[np.asarray(rec, bool)] > 0)
                    or any(p > 0 for p in powers))
