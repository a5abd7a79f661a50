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
