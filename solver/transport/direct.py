"""Direct light from Blender-style lights onto elements, in Cycles' units.

The result is irradiance H (W/m^2) per element, averaged over the element's
sample points with one shadow ray per point and light sample; the element then
starts with exitance E + rho * H (the first bounce, shot before iterating).
"""
from __future__ import annotations

import numpy as np

from ..scene import AreaLight, PointLight, SpotLight, SunLight
from .analytic import point_triangles_factor, subtriangle_points

SAMPLE_LEVEL = 2  # 4 points per element triangle


def _samples(el):
    pts, w = subtriangle_points(el.tris, SAMPLE_LEVEL)   # (n,2,s,3)
    w = w * el.tri_weight[:, :, None]
    n = el.n
    return pts.reshape(n, -1, 3), w.reshape(n, -1)


def _spot_mask(light, to_point_dir):
    cos_half = np.cos(light.spot_size / 2)
    c = to_point_dir @ (np.asarray(light.direction, float) / np.linalg.norm(light.direction))
    blend = (1 - cos_half) * light.spot_blend
    if blend <= 0:
        return (c > cos_half).astype(float)
    t = np.clip((c - cos_half) / blend, 0, 1)
    return t * t * (3 - 2 * t)


def direct_irradiance(el, vis, lights) -> np.ndarray:
    """(n,3) irradiance from all lights, averaged over each element's sample points."""
    H = np.zeros((el.n, 3))
    if not lights:
        return H
    pts, w = _samples(el)
    n, S = w.shape
    W = w.reshape(-1)
    E = irradiance_at(pts.reshape(-1, 3), np.repeat(el.normal, S, axis=0), vis, lights, el.diagonal, W > 0)
    return (E * W[:, None]).reshape(n, S, 3).sum(1) / el.area[:, None]


def irradiance_at(P, N, vis, lights, diagonal, live_pt=None) -> np.ndarray:
    """(k,3) irradiance at points P (k,3) with normals N from all lights (the
    corners' final gather samples the lights here, at each corner's own point).
    `live_pt`: points to evaluate (the rest get 0)."""
    out = np.zeros((len(P), 3))
    live_pt = np.ones(len(P), bool) if live_pt is None else live_pt
    far = 4.0 * diagonal
    for light in lights:
        e = np.zeros(len(P))
        if isinstance(light, (PointLight, SpotLight)):
            r = np.asarray(light.position, float) - P
            d2 = np.einsum("ij,ij->i", r, r)
            d = np.sqrt(d2)
            cos = np.einsum("ij,ij->i", r, N) / d
            e = np.clip(cos, 0, None) / d2 / (4 * np.pi)
            if isinstance(light, SpotLight):
                e *= _spot_mask(light, -r / d[:, None])
            live = (e > 0) & live_pt
            if live.any():
                e[live] *= vis.visible(P[live], N[live], np.broadcast_to(light.position, (int(live.sum()), 3)))
            power = np.asarray(light.power, float)
        elif isinstance(light, SunLight):
            to_sun = -np.asarray(light.direction, float) / np.linalg.norm(light.direction)
            e = np.clip(N @ to_sun, 0, None)
            live = (e > 0) & live_pt
            if live.any():
                e[live] *= vis.visible(P[live], N[live], P[live] + far * to_sun)
            power = np.asarray(light.irradiance, float)
        elif isinstance(light, AreaLight):
            poly = np.asarray(light.polygon, float)
            fan = np.stack([np.repeat(poly[:1], len(poly) - 2, 0), poly[1:-1], poly[2:]], axis=1)
            ln = np.cross(poly[1] - poly[0], poly[2] - poly[0])
            area = 0.5 * np.linalg.norm(np.cross(fan[:, 1] - fan[:, 0], fan[:, 2] - fan[:, 0]), axis=1).sum()
            ln /= np.linalg.norm(ln)
            front = (P - poly.mean(0)) @ ln > 0           # one-sided: lit side only
            live = front & live_pt
            if live.any():
                Q = P[live]
                k = len(fan)
                f = point_triangles_factor(np.repeat(Q[:, None], k, 1), np.repeat(N[live][:, None], k, 1),
                                           np.broadcast_to(fan[None], (len(Q), k, 3, 3))).sum(1)
                # visibility: average over a few points on the light
                lp, lw = subtriangle_points(fan, 2)
                lp, lw = lp.reshape(-1, 3), lw.reshape(-1)
                pick = np.argsort(-lw)[:8]
                v = np.zeros(len(Q))
                hitp = f > 0
                for m in pick:
                    v[hitp] += vis.visible(Q[hitp], N[live][hitp], np.broadcast_to(lp[m] + 1e-6 * diagonal * ln, (int(hitp.sum()), 3)))
                e[live] = f * v / len(pick) / area        # H = (P/A) * F * V
            power = np.asarray(light.power, float)
        else:  # pragma: no cover - validated in SceneArrays
            continue
        out += e[:, None] * power[None, :]
    return out
