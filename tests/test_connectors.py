import numpy as np
import pytest

from pinball_model import DIRECTIONS, build_pinball
from snn_graph import (AllToAll, ConnectorError, Conv2d, FromList, GaussianAngular, GaussianKernel,
                       LateralInhibition, Neighbour, OneToOne, PopulationToOne, SumPool2d, angular_weights)


def dense(ex, n_pre, n_post):
    w = np.zeros((n_pre, n_post))
    np.add.at(w, (ex.pre, ex.post), ex.factor)
    return w


def test_gaussian_kernel_is_normalised_and_matches_the_paper_formula():
    k = GaussianKernel(3, 0.8).array()
    assert k.sum() == pytest.approx(1.0)
    g = lambda x, y: np.exp(-(x * x + y * y) / (2 * 0.8**2))  # noqa: E731
    assert k[1, 2] / k[1, 1] == pytest.approx(g(1, 0))
    assert k[0, 0] / k[1, 1] == pytest.approx(g(1, 1))


def test_conv2d_expansion_equals_a_direct_strided_correlation():
    rng = np.random.default_rng(1)
    kernel = tuple(tuple(r) for r in rng.random((3, 3)))
    conv = Conv2d(kernel, (2, 2), (1, 1, 1, 1))
    x = rng.random((10, 10))
    w = dense(conv.expand((10, 10), (5, 5)), 100, 25)
    got = (x.ravel() @ w).reshape(5, 5)
    xp = np.pad(x, 1)
    k = np.array(kernel)
    want = np.array([[(xp[2 * i:2 * i + 3, 2 * j:2 * j + 3] * k).sum() for j in range(5)] for i in range(5)])
    np.testing.assert_allclose(got, want)


def test_filter_map_cell_o_is_centred_on_input_pixel_2o():
    conv = Conv2d(GaussianKernel(3, 0.8), (2, 2), (1, 1, 1, 1))
    ex = conv.expand((128, 128), (64, 64))
    centre = GaussianKernel(3, 0.8).array()[1, 1]
    for oy, ox in [(0, 0), (10, 20), (63, 63)]:
        post = oy * 64 + ox
        sel = ex.post == post
        strongest = ex.pre[sel][np.argmax(ex.factor[sel])]
        assert divmod(int(strongest), 128) == (2 * oy, 2 * ox)
        assert ex.factor[sel].max() == pytest.approx(centre)


def test_conv2d_refuses_a_stride_that_does_not_tile_the_input():
    with pytest.raises(ConnectorError, match="does not tile"):
        Conv2d(GaussianKernel(3, 0.8), (2, 2), (0, 0, 0, 0)).check((128, 128), (63, 63))
    with pytest.raises(ConnectorError, match="gives 64x64"):
        Conv2d(GaussianKernel(3, 0.8), (2, 2), (1, 1, 1, 1)).check((128, 128), (63, 63))


def test_sumpool_segment_map_pads_64_to_66():
    pool = SumPool2d((3, 3), (1, 1, 1, 1))
    ex = pool.expand((64, 64), (22, 22))
    assert len(ex) == 4096 and np.array_equal(np.sort(ex.pre), np.arange(4096))  # each cell in one field
    fan_in = np.bincount(ex.post, minlength=484).reshape(22, 22)
    assert fan_in[0, 0] == 4 and fan_in[0, 5] == 6 and fan_in[5, 5] == 9 and fan_in[21, 21] == 4
    # filter cell (1, 1) is in field (0, 0); (2, 2) in field (1, 1)
    assert ex.post[ex.pre == 1 * 64 + 1][0] == 0
    assert ex.post[ex.pre == 2 * 64 + 2][0] == 1 * 22 + 1
    with pytest.raises(ConnectorError, match="do not tile"):
        SumPool2d((3, 3)).check((64, 64), (21, 21))


@pytest.mark.parametrize("angle", list(DIRECTIONS))
def test_tde_pairs_see_the_motion_reach_facilitation_first(angle):
    g = build_pinball()
    fac, trig = [p for p in g.projections if p.post == f"ds_{angle}" and p.receptor in ("facilitation", "trigger")]
    assert fac.receptor == "facilitation" and trig.receptor == "trigger"
    shape = g.populations[f"ds_{angle}"].shape
    a, b = g.expand(fac), g.expand(trig)
    assert np.array_equal(a.post, b.post) and len(a) == np.prod(shape)
    fy, fx = np.divmod(a.pre, 22)
    ty, tx = np.divmod(b.pre, 22)
    dx, dy = DIRECTIONS[angle]
    assert np.all(tx - fx == dx) and np.all(ty - fy == dy)
    # every pair of neighbouring cells along this axis appears exactly once
    assert len(set(zip(a.pre.tolist(), b.pre.tolist()))) == len(a)


def test_neighbour_refuses_offsets_outside_the_grid():
    with pytest.raises(ConnectorError, match="leaves the source grid"):
        Neighbour(dx=1, dy=1).check((22, 22), (22, 21))


def test_angular_weights_are_the_papers_normalised_gaussian():
    w = angular_weights(30.0)
    assert w.shape == (8, 36)
    np.testing.assert_allclose(w.sum(axis=0), 1.0)
    assert np.argmax(w[:, 0]) == 0 and np.argmax(w[:, 9]) == 2  # 0 deg <- ds_0; 90 deg <- ds_90
    assert w[1, 4] == pytest.approx(w[1, 5])  # 40 and 50 deg are symmetric about 45
    # narrower tuning concentrates the weight on the nearest direction
    assert angular_weights(10.0)[0, 0] > angular_weights(150.0)[0, 0]


def test_gaussian_angular_divides_w_ij_evenly_over_the_population():
    ex = GaussianAngular(30.0, 90.0).expand((21, 22), (36,))
    w = dense(ex, 462, 36)
    np.testing.assert_allclose(w.sum(axis=0), angular_weights(30.0)[2])
    assert np.allclose(w, w[0])  # every DS cell connects alike


def test_dense_connectors():
    assert len(OneToOne().expand((4,), (4,))) == 4
    assert len(AllToAll().expand((3,), (2,))) == 6
    li = LateralInhibition().expand((5,), (5,))
    assert len(li) == 20 and not np.any(li.pre == li.post)
    p = PopulationToOne(3).expand((2, 2), (8,))
    assert np.all(p.post == 3) and len(p) == 4
    with pytest.raises(ConnectorError):
        PopulationToOne(8).check((2, 2), (8,))
    fl = FromList(((0, 1, 0.5, 2.0), (1, 0, 1.0, 3.0))).expand((2,), (2,))
    assert fl.delay.tolist() == [2.0, 3.0] and fl.factor.tolist() == [0.5, 1.0]
    with pytest.raises(ConnectorError, match="not in 0..1"):
        FromList(((0, 2),)).check((2,), (2,))
