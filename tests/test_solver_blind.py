"""Back elements that see nothing get no work (solver/geometry/blind.py)."""
import numpy as np

from interleaved_radiosity.solver import SolveOptions, solve

from solver_helpers import quads_to_arrays


def room_of_planes(two_sided, rho=0.5, cells=3):
    """A closed unit room built as a user does: six separate gridded planes, each its
    own open surface (two_sided: what AUTO gives open surfaces)."""
    quads = []
    g = np.linspace(0, 1, cells + 1)
    for axis in range(3):
        for side in (0.0, 1.0):
            for i in range(cells):
                for j in range(cells):
                    u0, u1, v0, v1 = g[i], g[i + 1], g[j], g[j + 1]
                    corners = [(u0, v0), (u1, v0), (u1, v1), (u0, v1)]
                    q = []
                    for u, v in corners:
                        p = [0.0, 0.0, 0.0]
                        p[axis], p[(axis + 1) % 3], p[(axis + 2) % 3] = side, u, v
                        q.append(p)
                    if side == 1.0:          # face inwards: counter-clockwise seen from inside
                        q = q[::-1]
                    quads.append(q)
    return quads_to_arrays(quads, reflectance=rho, emission=1.0, two_sided=two_sided)


def test_backs_facing_the_void_are_skipped():
    auto = solve(room_of_planes(True), SolveOptions(method="exact", coarse_divisions=0))
    never = solve(room_of_planes(False), SolveOptions(method="exact", coarse_divisions=0))
    assert auto.stats["blind_backs_skipped"] == 6 * 9      # emitting backs too: their light leaves
    assert auto.elements.n == never.elements.n
    np.testing.assert_array_equal(auto.radiosity, never.radiosity)
    # a room lit by one emitting plane
    arr = room_of_planes(True)
    arr.face_emission[:] = 0
    arr.face_emission[0] = 5.0
    arr_never = room_of_planes(False)
    arr_never.face_emission[:] = 0
    arr_never.face_emission[0] = 5.0
    a = solve(arr, SolveOptions(method="exact", coarse_divisions=0))
    b = solve(arr_never, SolveOptions(method="exact", coarse_divisions=0))
    assert a.stats["blind_backs_skipped"] == 6 * 9
    np.testing.assert_array_equal(a.corners, b.corners)
    kept = solve(arr, SolveOptions(method="exact", coarse_divisions=0, skip_blind_backs=False))
    assert kept.elements.n == 2 * b.elements.n        # what the bake cost before


def test_furnace_of_separate_planes():
    """rho = 0.999: the room of planes is closed once its blind backs are gone."""
    rho = 0.999
    arr = room_of_planes(True, rho=rho)
    arr.face_emission[:] = 0
    arr.face_emission[:, :] = 1.0
    res = solve(arr, SolveOptions(method="exact", skip_blind_backs=True))
    front = ~res.elements.back
    np.testing.assert_allclose(res.radiosity[front], 1.0 / (1 - rho), rtol=1e-3)


def test_a_back_that_sees_something_is_kept():
    wall = [(0, 0, 0), (0, 1, 0), (0, 1, 1), (0, 0, 1)]          # faces +x; its back faces the void
    other = [(0.5, 0, 0), (0.5, 1, 0), (0.5, 1, 1), (0.5, 0, 1)]  # at x = 0.5, faces +x: its back sees the wall
    lamp = [(0.1, 0, 2), (0.1, 1, 2), (0.4, 1, 2), (0.4, 0, 2)]     # between them, facing down
    arr = quads_to_arrays([wall, other, lamp], reflectance=[[0.5] * 3, [0.5] * 3, [0.0] * 3],
                          emission=[[0.0] * 3, [0.0] * 3, [3.0] * 3], two_sided=True)
    res = solve(arr, SolveOptions(method="exact", coarse_divisions=0))
    kept = res.elements.face[res.elements.back]
    assert 1 in kept and 0 not in kept
    assert res.stats["blind_backs_skipped"] == 2   # the wall's back and the lamp's top
