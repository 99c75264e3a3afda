import pytest

from dwspipe.errors import InputError
from dwspipe.scene import Scene, find_scene, load_scene

FULL = """
[camera]
pixel_size_um = 23.0
frame_interval_s = 10.0
[cell]
center_px = [100.5, -20]
r_inner_mm = 12.7
r_outer_mm = 50.0
[analysis]
box_px = 16
threshold = 0.5
min_boxes = 2
connectivity = 4
mask = "mask.png"
[density]
annulus_mm = 5.0
window_s = 100.0
"""


def test_load_full_scene(tmp_path):
    p = tmp_path / "scene.toml"
    p.write_text(FULL)
    s = load_scene(p)
    assert s.camera.pixel_size_um == 23.0
    assert s.cell.center_px == (100.5, -20.0)
    assert s.analysis.connectivity == 4 and s.analysis.min_boxes == 2
    assert s.analysis.mask == str(tmp_path / "mask.png")  # resolved against the scene's folder
    assert s.density.window_s == 100.0
    assert s.has_geometry and s.has_radii
    assert find_scene(tmp_path) == p


def test_defaults_have_no_geometry():
    s = Scene().validated()
    assert not s.has_geometry
    assert s.camera.frame_interval_s == 10.0 and s.analysis.box_px == 16 and s.analysis.threshold == 0.5


def test_overrides_win_over_file(tmp_path):
    p = tmp_path / "scene.toml"
    p.write_text(FULL)
    s = load_scene(p).with_overrides(threshold=0.3, center_px=(1, 2), box_px=8, r_outer_mm=None)
    assert s.analysis.threshold == 0.3 and s.cell.center_px == (1.0, 2.0) and s.analysis.box_px == 8
    assert s.cell.r_outer_mm == 50.0  # None means "not given"


@pytest.mark.parametrize(
    "text, words",
    [
        ("[camera]\npixel_size_um = -1\n", "pixel_size_um"),
        ("[camera]\nframe_interval_s = 0\n", "frame_interval_s"),
        ("[analysis]\nthreshold = 1.5\n", "threshold"),
        ("[analysis]\nthreshold = -1\n", "threshold"),
        ("[analysis]\nconnectivity = 6\n", "connectivity"),
        ("[analysis]\nbox_px = 2.5\n", "box_px"),
        ("[analysis]\nthresold = 0.5\n", "thresold"),
        ("[cameras]\npixel_size_um = 1\n", "cameras"),
        ("[cell]\ncenter_px = [1]\n", "center_px"),
        ("[cell]\nr_inner_mm = 50\nr_outer_mm = 10\n", "r_inner_mm"),
        ("not toml = = =", "TOML"),
    ],
)
def test_bad_scene_names_key_and_file(tmp_path, text, words):
    p = tmp_path / "scene.toml"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        load_scene(p)
    msg = str(e.value)
    assert words in msg and str(p) in msg and "\n" not in msg


def test_unknown_override_key():
    with pytest.raises(InputError, match="unknown scene key 'nope'"):
        Scene().with_overrides(nope=1)


def test_missing_scene_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_scene(tmp_path / "missing.toml")


def test_to_dict_roundtrip(tmp_path):
    p = tmp_path / "scene.toml"
    p.write_text(FULL)
    s = load_scene(p)
    d = s.to_dict()
    s2 = Scene.from_dict(d)
    assert s2 == s
