"""Where a user scene's light goes wrong: row sums against Monte Carlo, and a lamp's gap.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.lamp_gap --scene user_cornell --rays 4096
    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.lamp_gap --scene user_cornell --sides --samples 512

Row sums: the scene (benchmarks/user_scenes.py) exported as a bake exports
it, the whole form-factor matrix built, and each element's row sum of F
against cosine-weighted rays from points spread over it, counting first hits
on the front of an element (an Embree scene of this script's own over the
elements' triangles). Printed per object, area-weighted, for the elements
that see something.

--sides: the same scene solved without the final gather (element values,
slits off) with its lamp two-sided (as a mesh emits in Cycles) and one-sided
(its back element dropped), against Cycles with the lamp as it is and with
its back's emission cut by a Backfacing node; each object's area-weighted
mean. The two differences are the light that leaves the gap between lamp and
ceiling, ours and Cycles'.
"""
from __future__ import annotations

import argparse

import bpy
import numpy as np

import interleaved_radiosity
from interleaved_radiosity.operators.bridge import export as export_mod
from interleaved_radiosity.operators.bridge.oracle import attribute_colours, corner_weights, cycles_bake
from interleaved_radiosity.solver.options import SolveOptions
from interleaved_radiosity.solver.solve import Solver

from . import user_scenes


def front_hits(el, rays, rng, batch=256):
    """(n,) each element's row sum by Monte Carlo: the share of its `rays` whose first hit is an element's front."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    tv = el.tri_vertices
    lo, hi = tv.reshape(-1, 3).min(0), tv.reshape(-1, 3).max(0)
    scale = float(np.linalg.norm(hi - lo))
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray((tv - lo) / scale, np.float32))
    tn = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
    te = el.tri_element
    two = np.zeros(int(el.face.max()) + 1, bool)
    two[el.face[el.back]] = True
    tris, w = el.tris, el.tri_weight
    a = 0.5 * np.linalg.norm(np.cross(tris[:, :, 1] - tris[:, :, 0], tris[:, :, 2] - tris[:, :, 0]), axis=-1) * w
    nrm = el.normal
    helper = np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(nrm, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(nrm, u)
    out = np.zeros(el.n)
    for start in range(0, el.n, batch):
        ids = np.arange(start, min(el.n, start + batch))
        e = np.repeat(ids, rays)
        T = tris[e, (rng.random(len(e)) < a[e, 1] / a[e].sum(1)).astype(int)]
        s, r2 = np.sqrt(rng.random(len(e))), rng.random(len(e))
        P = (1 - s)[:, None] * T[:, 0] + (s * (1 - r2))[:, None] * T[:, 1] + (s * r2)[:, None] * T[:, 2]
        r, phi = np.sqrt(rng.random(len(e))), 2 * np.pi * rng.random(len(e))
        D = ((r * np.cos(phi))[:, None] * u[e] + (r * np.sin(phi))[:, None] * v[e]
             + np.sqrt(1 - r * r)[:, None] * nrm[e])
        O = (P + 1e-7 * scale * nrm[e] - lo) / scale
        prim = np.asarray(scene.run(np.ascontiguousarray(O, np.float32), np.ascontiguousarray(D, np.float32),
                                    query="INTERSECT"))
        hit = prim >= 0
        front = np.zeros(len(e), bool)
        # a two-sided face's two triangles coincide and Embree returns either:
        # a hit on one is a front hit on one of its sides
        front[hit] = (np.einsum("kc,kc->k", D[hit], tn[prim[hit]]) < 0) | two[el.face[te[prim[hit]]]]
        out[ids] = front.reshape(len(ids), rays).mean(1)
    return out


def _export():
    ex = export_mod.export_scene(bpy.context.evaluated_depsgraph_get())
    face_obj = np.zeros(ex.arrays.n_faces, int)
    for k, om in enumerate(ex.objects):
        face_obj[om.face_start:om.face_start + om.face_count] = k
    return ex, face_obj


def row_sums(args):
    ex, face_obj = _export()
    s = Solver(ex.arrays, SolveOptions(storage="matrix", corner_gather=False), defer=True)
    s.build()
    el = s.elements
    ours = np.asarray(s.rows.G, np.float64).sum(1) / el.area
    mc = front_hits(el, args.rays, np.random.default_rng(args.seed))
    print(f"{el.n} elements, {args.rays} rays each (one standard deviation at most {0.5 / args.rays ** 0.5:.4f})")
    print("| object | elements | ours | Monte Carlo | ours - MC | per element: p5, p95 |\n|---|---|---|---|---|---|")
    for k, om in enumerate(ex.objects):
        m = (face_obj[el.face] == k) & (ours > 1e-3)
        if m.any():
            d = ours[m] - mc[m]
            print(f"| {om.name} | {m.sum()} | {np.average(ours[m], weights=el.area[m]):.4f} "
                  f"| {np.average(mc[m], weights=el.area[m]):.4f} | {np.average(d, weights=el.area[m]):+.4f} "
                  f"| {np.percentile(d, 5):+.4f}, {np.percentile(d, 95):+.4f} |")


def _flat_means(ex, face_obj, lamp, one_sided):
    arr = ex.arrays
    sides = arr.face_two_sided.copy()
    if one_sided:
        arr.face_two_sided[lamp.face_start:lamp.face_start + lamp.face_count] = False
    s = Solver(arr, SolveOptions(storage="matrix", corner_gather=False, open_slits=False, tolerance=1e-7))
    arr.face_two_sided[:] = sides
    while not s.advance():
        pass
    el, B = s.elements, s.state.B
    return {om.name: np.average(B[m].mean(1), weights=el.area[m]) / np.pi
            for k, om in enumerate(ex.objects) if (m := (face_obj[el.face] == k) & ~el.back).any()}


def _cut_back_emission(mat):
    """Cycles: the material's emission times (1 - Backfacing): a one-sided lamp."""
    nt = mat.node_tree
    bsdf = next(n for n in nt.nodes if n.type == "BSDF_PRINCIPLED")
    geo, sub, mul = (nt.nodes.new(t) for t in ("ShaderNodeNewGeometry", "ShaderNodeMath", "ShaderNodeMath"))
    sub.operation, mul.operation = "SUBTRACT", "MULTIPLY"
    sub.inputs[0].default_value = 1.0
    mul.inputs[1].default_value = bsdf.inputs["Emission Strength"].default_value
    nt.links.new(geo.outputs["Backfacing"], sub.inputs[1])
    nt.links.new(sub.outputs[0], mul.inputs[0])
    nt.links.new(mul.outputs[0], bsdf.inputs["Emission Strength"])


def sides(args, scene):
    ex, face_obj = _export()
    (lamp_name,) = scene.emitters
    lamp = next(om for om in ex.objects if om.name == lamp_name)
    ours = {side: _flat_means(ex, face_obj, lamp, side == "one") for side in ("two", "one")}
    cyc = {}
    for side in ("two", "one"):
        if side == "one":
            for slot in bpy.data.objects[lamp_name].material_slots:
                _cut_back_emission(slot.material)
        cycles_bake(scene.objects, "Cycles_" + side, args.samples, seed=args.seed)
        cyc[side] = {}
        for o in scene.objects:
            w = corner_weights(o.data)
            c = attribute_colours(o, "Cycles_" + side)[:, :3]
            cyc[side][o.name] = float(((w[:, None] * c).sum(0) / w.sum()).mean())
    print(f"Cycles {args.samples} samples; element means (no final gather) against Cycles' corner means\n")
    print("| object | ours, two-sided lamp | one-sided | Cycles two-sided | one-sided | ours / Cycles (two) "
          "| (one) | the gap's light: ours / Cycles |\n|---|---|---|---|---|---|---|---|")
    for o in scene.objects:
        n = o.name
        if n == lamp_name:
            continue
        o2, o1, c2, c1 = ours["two"][n], ours["one"][n], cyc["two"][n], cyc["one"][n]
        print(f"| {n} | {o2:.5f} | {o1:.5f} | {c2:.5f} | {c1:.5f} | {o2 / c2:.4f} | {o1 / c1:.4f} "
              f"| {(o2 - o1) / (c2 - c1):.2f} |")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="user_cornell", choices=sorted(user_scenes.BUILDERS))
    ap.add_argument("--rays", type=int, default=4096)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--sides", action="store_true", help="the lamp two- and one-sided, ours and Cycles'")
    ap.add_argument("--samples", type=int, default=512)
    args = ap.parse_args(argv)
    interleaved_radiosity.register()
    scene = user_scenes.BUILDERS[args.scene]()
    if args.sides:
        sides(args, scene)
    else:
        row_sums(args)


if __name__ == "__main__":
    main()
