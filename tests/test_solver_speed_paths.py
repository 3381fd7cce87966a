"""Work moved onto the ray threads gives the same numbers (session 9): the dense
matrix's products split over them, and each row's largest entry found by the
corners' far probes themselves rather than by a numpy pass over the matrix."""
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from interleaved_radiosity.solver import SolveOptions
from interleaved_radiosity.solver.scenes import cornell_box, to_arrays
from interleaved_radiosity.solver.solve import Solver
from interleaved_radiosity.solver.transport import corner_kernels, dense, kernels
from interleaved_radiosity.solver.transport.dense import DenseMatrix


def test_split_products_are_the_serial_ones_bit_for_bit():
    assert kernels.AVAILABLE
    rng = np.random.default_rng(2)
    G = rng.random((1201, 1201)).astype(np.float32)
    X = rng.random((1201, 3))
    serial = DenseMatrix(G)
    split = DenseMatrix(G)
    pool = ThreadPoolExecutor(2)
    calls = []

    def run(fn, items):
        calls.append(len(items))
        return list(pool.map(fn, items))
    split.map = run
    np.testing.assert_array_equal(split.times(X), serial.times(X))
    np.testing.assert_array_equal(split._product()(100, 1100, X), serial._product()(100, 1100, X))
    assert calls == [2, 2]                        # both went to the threads
    small = split._product()(0, dense.PARALLEL_PRODUCT // 1201 - 1, X)    # too small to split
    assert calls == [2, 2] and small.shape[0] == dense.PARALLEL_PRODUCT // 1201 - 1


def test_the_solver_hands_its_threads_to_the_matrix():
    arr = to_arrays(cornell_box(cell_size=0.1)).validated()
    s = Solver(arr, SolveOptions(method="gathering", tolerance=1e-3))
    assert isinstance(s.rows, DenseMatrix) and s.rows.map == s.visibility.map


def test_far_probes_find_the_rows_largest_themselves():
    assert kernels.AVAILABLE
    rng = np.random.default_rng(4)
    n = 300
    G = (rng.random((n, n)) ** 4).astype(np.float32)
    G[7, 7] = 5.0                                 # a row whose largest is its own (left out)
    skip = np.zeros(n, bool)
    skip[[3, 50]] = True
    emit = np.flatnonzero(skip)
    start = np.zeros(n + 1, np.int64)
    members = np.zeros(0, np.int64)
    rows = np.arange(n, dtype=np.int64)
    out = []
    for rmax in (G.max(1).astype(np.float64), np.full(n, np.nan)):
        top, w = np.zeros((n, 16), np.int64), np.zeros((n, 16))
        corner_kernels.far_probes(G, rows, rows, rmax, skip, emit, start, members, top, w)
        out.append((top, w, rmax))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
    np.testing.assert_array_equal(out[1][2], G.max(1).astype(np.float64))
