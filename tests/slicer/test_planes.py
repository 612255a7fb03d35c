"""Layer planes: first layer, regular layers, and the remainder at the top."""

import numpy as np
import pytest

from qr3d_slice.errors import QR3DError
from qr3d_slice.profile import replace_settings
from qr3d_slice.slicer.planes import layer_planes, mid_heights


def thick(planes):
    return np.array([b - a for a, b in planes])


def test_exact_fit(profile):
    planes = layer_planes(profile, 0.2 + 10 * 0.14)
    t = thick(planes)
    assert len(planes) == 11
    assert t[0] == pytest.approx(0.2)
    np.testing.assert_allclose(t[1:], 0.14, atol=1e-9)


@pytest.mark.parametrize("height", [1.0, 2.0, 3.03, 5.555, 0.21, 0.25, 0.3, 0.36, 17.0])
def test_planes_tile_the_part(profile, height):
    planes = layer_planes(profile, height)
    assert planes[0][0] == 0.0 and planes[-1][1] == height
    for (a, b), (c, d) in zip(planes, planes[1:]):
        assert b == pytest.approx(c) and b > a
    t = thick(planes)
    h = profile.process.layer_height_mm
    if len(t) > 1:
        assert t[0] == pytest.approx(0.2)
        assert (t[1:] >= h / 2 - 1e-9).all() and (t[1:] <= h + 1e-9).all()
    else:
        assert t[0] <= 0.2 + h / 2 + 1e-9


def test_small_remainder_is_shared_by_the_last_two_layers(profile):
    planes = layer_planes(profile, 0.2 + 5 * 0.14 + 0.03)
    t = thick(planes)
    assert len(t) == 7
    np.testing.assert_allclose(t[-2:], (0.14 + 0.03) / 2)


def test_large_remainder_is_a_thinner_last_layer(profile):
    t = thick(layer_planes(profile, 0.2 + 5 * 0.14 + 0.1))
    assert len(t) == 7 and t[-1] == pytest.approx(0.1)


def test_mid_heights(profile):
    planes = layer_planes(profile, 1.0)
    assert mid_heights(planes)[0] == pytest.approx(0.1)


def test_other_layer_height(profile):
    p = replace_settings(profile, process={"layer_height_mm": 0.29})
    t = thick(layer_planes(p, 3.0))
    assert (t[1:-2] == pytest.approx(0.29))


@pytest.mark.parametrize("height", [0.0, -1.0, 181.0])
def test_bad_heights(profile, height):
    with pytest.raises(QR3DError):
        layer_planes(profile, height)


def test_make_layers_pairs_planes_and_regions(profile):
    from shapely.geometry import box
    from qr3d_slice.slicer.layer import make_layers
    planes = layer_planes(profile, 1.0)
    regions = [box(0, 0, 1, 1)] * len(planes)
    layers = make_layers(planes, regions, z0=5.0)
    assert [l.index for l in layers] == list(range(len(planes)))
    assert layers[0].z_bottom == pytest.approx(5.0) and layers[-1].z == pytest.approx(6.0)
    assert all(l.region.geom_type == "MultiPolygon" for l in layers)
    with pytest.raises(ValueError):
        make_layers(planes, regions[:-1])
