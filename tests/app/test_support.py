import numpy as np
import pytest

from bagreg.app.support import Roi, parse_roi, roi_mask
from bagreg.errors import ConfigError
from bagreg.geometry import make_transform


def test_parse_roi_four_or_six_bounds():
    assert parse_roi("0,1,-0.5,0.5") == Roi(0.0, 1.0, -0.5, 0.5)
    r = parse_roi("0,1,-0.5,0.5,0.1,2")
    assert (r.zmin, r.zmax) == (0.1, 2.0)
    assert r.as_list() == [0.0, 1.0, -0.5, 0.5, 0.1, 2.0]
    assert parse_roi("0,1,0,1").as_list()[4:] == [None, None]


@pytest.mark.parametrize("text", ["0,1,0", "0,1,0,1,2", "a,b,c,d", "0,1,0,nan"])
def test_parse_roi_rejects_bad_lists(text):
    with pytest.raises(ConfigError, match="xmin,xmax,ymin,ymax"):
        parse_roi(text)


def test_roi_bounds_must_be_ordered():
    with pytest.raises(ConfigError, match=r"ymin 1\.0 must be below ymax 0\.0"):
        parse_roi("0,1,1,0")


def test_roi_mask_in_the_base_frame():
    T_base_camera = make_transform(np.diag([1.0, -1.0, -1.0]), np.array([0.5, 0.0, 2.0]))
    cam = np.array([[0.0, 0.0, 1.9], [0.8, 0.0, 1.9], [0.0, 0.0, 0.5]])  # base x 0.5, 1.3, 0.5
    roi = Roi(0.0, 1.0, -1.0, 1.0, 0.0, 1.0)  # base z 0.1, 0.1, 1.5
    np.testing.assert_array_equal(roi_mask(cam, roi, T_base_camera), [True, False, False])
    assert roi_mask(cam, None, T_base_camera).all()


def test_a_frame_without_a_plane_is_refused_in_one_line(rng):
    from bagreg.app.locate import locate
    from bagreg.errors import BagregError

    cloud = rng.uniform([-1, -1, 1], [1, 1, 3], (50000, 3))  # no surface to stand on
    for template in ("cement_25kg", "box:0.4x0.3x0.2"):
        with pytest.raises(BagregError, match="no plane to stand on"):
            locate(cloud, template)


def test_a_deck_mostly_hidden_is_found_through_heavy_noise(rng):
    """A stereo camera 3 m up: the floor holds most of the frame, the deck between the
    cartons 1.5% of it, spread by 12 mm noise over five 1 cm bins (none over 0.6%): the
    deck is still a plane in view, the support under the cartons, not the floor."""
    from bagreg.app.support import choose_support, parallel_planes

    def plane(n, z, sigma=0.012):
        xy = rng.uniform(-1.0, 1.0, (n, 2))
        return np.column_stack([xy, z + rng.normal(0.0, sigma, n)])

    # camera frame looking down (z away from the camera): floor 2.9 m, deck 2.77 m away,
    # tops of 0.15 m cartons on the deck
    pts = np.concatenate([plane(17000, 2.9), plane(300, 2.77), plane(2500, 2.62)])
    offsets = [d for _, d in parallel_planes(pts)]
    assert min(abs(d - 2.77) for d in offsets) < 0.01
    assert choose_support(pts, [0.15]).offset == pytest.approx(2.77, abs=0.01)


def test_no_plane_in_a_noisy_cloud(rng):
    """Widening the histogram's bins with the noise finds no plane in a cloud that has none."""
    from bagreg.app.support import parallel_planes

    assert parallel_planes(rng.uniform([-1, -1, 1], [1, 1, 3], (50000, 3))) == []
