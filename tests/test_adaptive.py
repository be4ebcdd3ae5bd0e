"""Adaptive maps (sweep.method = "adaptive", accplat.search.refine): the class of every cell from a coarse grid
refined where classes disagree, against running every cell; what it can miss; and Figs. 5-8 at their shipped
41 x 41 resolution cell for cell the same as the full grid."""

import numpy as np
import pytest

from accplat import experiments, search, store


def brute(shape, f):
    """Every cell's class."""
    i, j = np.indices(shape)
    return f(i, j)


def counted(f, shape):
    """A classify callback over flat indices that counts the cells it is asked for."""
    asked = []

    def classify(flat):
        asked.append(flat.size)
        i, j = np.unravel_index(flat, shape)
        return f(i, j)

    return classify, asked


@pytest.mark.parametrize("shape, coarse", [((41, 41), (4, 4)), ((161, 97), (16, 8)), ((30, 7), (3, 2))])
def test_refine_finds_every_cell_of_smooth_regions_running_a_part(shape, coarse):
    """A disc and a half-plane (regions larger than a coarse block): every cell's class equals the brute-force
    one, every cell the kernel would be asked for is asked once, and fewer than all are asked."""
    def f(i, j):
        return ((i - shape[0] * 0.4) ** 2 + (j - shape[1] * 0.6) ** 2 < (0.3 * min(shape)) ** 2).astype(int) + \
            2 * (i + 0.5 * j > 0.7 * shape[0])

    classify, asked = counted(f, shape)
    cls, ran, batches = search.refine(shape, classify, np.zeros(shape, dtype=int), coarse)
    assert np.array_equal(cls, brute(shape, f))
    assert sum(asked) == ran.sum() < np.prod(shape) and batches == len(asked)
    assert ran[::coarse[0], ::coarse[1]].all() and ran[-1, -1]


def test_refine_misses_an_island_inside_an_agreeing_block_unless_a_known_class_cuts_it():
    """The stated limit: a one-cell island strictly inside a coarse block whose corners agree is not seen; a
    known (linear) class that changes inside the block makes it refined, and then the island is found."""
    shape = (33, 33)
    f = lambda i, j: ((i == 5) & (j == 6)).astype(int)  # noqa: E731
    cls, ran, _ = search.refine(shape, counted(f, shape)[0], np.zeros(shape, dtype=int), (8, 8))
    assert cls[5, 6] == 0 and not ran[5, 6] and cls.sum() == 0
    known = np.zeros(shape, dtype=int)
    known[:, 6:] = 1  # e.g. the string-stability line crossing that block
    cls, ran, _ = search.refine(shape, counted(f, shape)[0], known, (8, 8))
    assert cls[5, 6] == 1 and ran[5, 6] and np.array_equal(cls, brute(shape, f))


def test_coarse_step():
    assert search.coarse_step(41, 11) == 4 and search.coarse_step(401, 11) == 40 and search.coarse_step(5, 11) == 1


@pytest.mark.parametrize("name", ["fig05", pytest.param("fig06", marks=pytest.mark.slow),
                                  pytest.param("fig07", marks=pytest.mark.slow),
                                  pytest.param("fig08", marks=pytest.mark.slow)])
def test_the_adaptive_map_gives_the_full_grids_classes_at_41_by_41(name, shipped_results, tmp_path):
    """Figs. 5-8 with sweep.method = "adaptive": every cell's collision verdict and every column's bisected
    boundary equal the full grid's (the shipped "grid" tables), with fewer kernel runs; the table says which
    cells ran, and the metadata how many were run and inferred."""
    grid = experiments.run(experiments.load_experiment(name), shipped_results)  # the shipped table, run once
    adaptive = experiments.run(experiments.load_experiment(name, ["sweep.method=adaptive"]), tmp_path)
    tg, mg = store.read_table(grid.path)
    ta, ma = store.read_table(adaptive.path)
    assert np.array_equal(tg["collided"].to_numpy(), ta["collided"].to_numpy())
    assert np.array_equal(tg["boundary_collision"].to_numpy(), ta["boundary_collision"].to_numpy(), equal_nan=True)
    assert np.array_equal(tg["string_stable"].to_numpy(), ta["string_stable"].to_numpy())
    assert ma["cells_run"] + ma["cells_inferred"] == len(ta) and ma["cells_run"] == int(ta["run"].sum())
    assert ma["kernel_runs"] < mg["kernel_runs"] and "run" not in tg.columns
    ran = ta["run"].to_numpy()
    assert np.array_equal(tg["min_headway"].to_numpy()[ran], ta["min_headway"].to_numpy()[ran])
