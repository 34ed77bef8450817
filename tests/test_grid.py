"""Grid geometry: the one place that maps points to cells for every package."""

import math

import numpy as np
import pytest

from fire_env.grid import Grid, GridParams
from fire_env.params import ParameterError


def test_paper_grid_shape_and_centres():
    g = Grid.square(4.0, 0.1)
    assert g.shape == (40, 40)
    assert g.bounds == pytest.approx((-2.0, 2.0, -2.0, 2.0))
    assert g.x_centres[0] == pytest.approx(-1.95)
    assert g.y_centres[-1] == pytest.approx(1.95)
    assert g.area_m2 == pytest.approx(16.0)


def test_point_index_round_trip_on_every_cell():
    g = Grid.square(3.5, 0.05, center_x_m=1.0, center_y_m=-2.0)
    for row in range(0, g.ny, 7):
        for col in range(0, g.nx, 5):
            x, y = g.point_of(row, col)
            assert g.index_of(x, y) == (row, col)


def test_rows_are_y_and_row_zero_is_lowest_y():
    g = Grid.square(4.0, 0.1)
    assert g.index_of(-1.99, 1.99) == (39, 0)      # top-left in the map: last row, first col
    assert g.index_of(1.99, -1.99) == (0, 39)


def test_edges_belong_to_the_last_cell_and_outside_is_refused():
    g = Grid.square(4.0, 0.1)
    assert g.index_of(2.0, 2.0) == (39, 39)
    for x, y in [(2.0001, 0.0), (0.0, -2.1), (math.nan, 0.0)]:
        with pytest.raises(ValueError, match='outside the domain'):
            g.index_of(x, y)
    with pytest.raises(IndexError):
        g.point_of(40, 0)


def test_window_covers_the_disc_and_is_clipped():
    g = Grid.square(4.0, 0.1)
    rows, cols = g.window(0.0, 0.0, 0.5)
    xs, ys = g.x_centres[cols], g.y_centres[rows]
    x, y = np.meshgrid(g.x_centres, g.y_centres)
    inside = np.hypot(x, y) <= 0.5
    # Every cell centre within the radius is in the window.
    r_in, c_in = np.nonzero(inside)
    assert rows.start <= r_in.min() and r_in.max() < rows.stop
    assert cols.start <= c_in.min() and c_in.max() < cols.stop
    assert xs.min() >= -0.6 and ys.max() <= 0.6
    rows, cols = g.window(1.95, -1.95, 0.3)
    assert rows.start == 0 and cols.stop == 40
    rows, cols = g.window(10.0, 10.0, 0.3)
    assert rows.stop - rows.start <= 0 or cols.stop - cols.start <= 0


@pytest.mark.parametrize('cell', [0.1, 0.05, 0.025])
def test_disc_coverage_has_the_disc_area_on_every_resolution(cell):
    g = Grid.square(4.0, cell)
    area = g.disc_coverage(-0.3, 0.4, 0.15).sum() * g.cell_area_m2
    assert area == pytest.approx(math.pi * 0.15 ** 2, rel=0.03)


def test_cell_size_must_divide_the_side():
    with pytest.raises(ParameterError, match='grid.cell_m'):
        GridParams(side_m=4.0, cell_m=0.3)
    GridParams(side_m=4.0, cell_m=0.1)   # 4.0 / 0.1 is 39.999... in floating point


@pytest.mark.parametrize('side,cell', [(-4.0, 0.1), (4.0, 0.0), (4.0, -0.1)])
def test_non_positive_sizes_are_refused(side, cell):
    with pytest.raises(ParameterError, match='grid.(side|cell)_m'):
        GridParams(side_m=side, cell_m=cell)
