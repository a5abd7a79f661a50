import numpy as np

from bagreg.app.locate import locate, resolve_template
from bagreg.app.pictures import locate_html, plot_locate_png
from bagreg.data.scenes import SceneConfig, render_scene
from bagreg.io import depth_to_points


def test_pictures_show_located_bags_and_rejected_fits(tmp_path):
    """The PNG and the HTML view draw each located bag, and each rejected fit with the
    check it failed (in the HTML as a trace hidden until clicked)."""
    scene = render_scene(
        1, SceneConfig(bags=(2, 2), second_layer_probability=0.0, templates=("cement_25kg",))
    )
    cloud = depth_to_points(scene.depth, scene.intrinsics).reshape(-1, 3)
    cloud = cloud[np.isfinite(cloud).all(axis=1)]
    name = scene.bags[0].template
    res = locate(cloud, name, scene.T_base_camera)
    # a far smaller sack than the one in the scene: its fits fail the checks
    wrong = locate(cloud, "flour_10kg", scene.T_base_camera)
    assert res.bags and not wrong.bags and any(r.T_frame_bag is not None for r in wrong.rejected)
    for r, label in ((res, "ok"), (wrong, "wrong")):
        tmpl = resolve_template(name if r is res else "flour_10kg")[1]
        png = plot_locate_png(cloud, tmpl, r, tmp_path / f"{label}.png", scene.T_base_camera)
        html = locate_html(cloud, tmpl, r, tmp_path / f"{label}.html", scene.T_base_camera)
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        text = html.read_text()
        assert ("bag 1 (" in text) == (r is res)
        assert ("rejected (" in text) == any(
            x.T_frame_bag is not None and x.check != "duplicate" for x in r.rejected
        )
    assert "rejected (" in (tmp_path / "wrong.html").read_text()
