"""solver.scene.toml_io: the bundled scenes, scene files (read bounded, refused unless regular
UTF-8 files), load_scene and scene_from_toml."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from _scene_texts import BUNDLED, MINIMAL
from solver.core import limits
from solver.core.kernels import DEFAULT_NEIGHBOURS
from solver.scene import Fluid, Numerics, SceneError, list_scenes, load_scene, scene_from_toml

SCENES_DIR = Path(__file__).resolve().parents[2] / "solver" / "scenes"


def test_list_scenes_lists_all_bundled_scenes():
    scenes = dict(list_scenes())
    # Every file of the folder, through importlib.resources (more may be added than BUNDLED).
    assert sorted(scenes) == sorted(p.stem for p in SCENES_DIR.glob("*.toml"))
    assert set(BUNDLED) <= set(scenes)
    assert all(desc for desc in scenes.values())
    assert list(scenes) == sorted(scenes)


def test_default_scene_keeps_its_file_text():
    scene = load_scene("still_water_2d")
    assert scene.toml_text.startswith("# Still water")
    assert scene.toml_text == (SCENES_DIR / "still_water_2d.toml").read_text(encoding="utf-8")
    assert scene.spacing == 0.02 and scene.gravity == (0.0, -9.81)
    assert scene.walls[0].faces == ("-x", "+x", "-y")
    assert scene.domain.periodic == (False, False)
    assert scene.fluid.clamp_negative_pressure is False  # docs/method.md, "no pressure clamp"


def test_load_scene_from_path(tmp_path):
    path = tmp_path / "my_tank.toml"
    path.write_text(MINIMAL)
    scene = load_scene(path)
    assert scene.name == "my_tank" and scene.source == str(path)
    # Defaults from the dataclasses and the dimension.
    assert scene.neighbours == float(DEFAULT_NEIGHBOURS[2]) == 24.0
    assert scene.kernel == "wendland_c2"
    assert scene.fluid.rho0 == Fluid(c_s=1.0).rho0 and scene.numerics.alpha == Numerics().alpha
    assert scene.numerics.dt is None and scene.numerics.max_steps is None
    assert scene.blocks[0].velocity == (0.0, 0.0) and scene.walls[0].layers == 3
    assert load_scene(str(path)) == scene


def test_a_name_with_a_separator_or_an_existing_file_is_a_path(tmp_path, monkeypatch):
    (tmp_path / "tank").write_text(MINIMAL)  # no .toml suffix: read because it exists
    monkeypatch.chdir(tmp_path)
    scene = load_scene("tank")
    assert scene.name == "tank" and scene.source == "tank"
    with pytest.raises(SceneError, match="cannot read scene file sub/tank"):
        load_scene("sub/tank")  # a separator: a path, never a bundled name


def test_unknown_scene_name_suggests():
    with pytest.raises(SceneError, match="did you mean 'dam_break_2d'"):
        load_scene("dam_brake_2d")
    with pytest.raises(SceneError) as err:
        load_scene("nothing_like_it")
    assert "did you mean" not in str(err.value)
    assert all(name in str(err.value) for name in BUNDLED)  # the bundled names are listed


def test_missing_file():
    with pytest.raises(SceneError, match="no_such.toml"):
        load_scene("/nonexistent/no_such.toml")


def test_a_folder_a_fifo_and_a_device_are_refused_unread(tmp_path):
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    with pytest.raises(SceneError, match="folder.toml"):
        load_scene(folder)
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    with pytest.raises(SceneError, match=r"pipe.toml: is a FIFO \(named pipe\), not a regular"):
        load_scene(fifo)  # returns at once: opened non-blocking, never read
    with pytest.raises(SceneError, match="/dev/zero: is a character device"):
        load_scene(Path("/dev/zero"))


def test_a_file_over_the_bound_is_refused(tmp_path):
    path = tmp_path / "big.toml"
    text = MINIMAL + "#" * (limits.MAX_SCENE_BYTES - len(MINIMAL.encode()))
    path.write_text(text)  # exactly at the bound: read
    assert load_scene(path).spacing == 0.1
    path.write_text(text + "#")
    with pytest.raises(SceneError, match=f"{limits.MAX_SCENE_BYTES + 1} bytes, over the "
                                         f"{limits.MAX_SCENE_BYTES}-byte bound"):
        load_scene(path)


def test_non_utf8_and_deeply_nested_files_name_the_file(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("description = 'caf\xe9'\n".encode("latin-1"))
    with pytest.raises(SceneError, match=r"latin1.toml: not UTF-8 text \(byte 0xe9"):
        load_scene(bad)
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 20000 + "]" * 20000 + "\n")
    with pytest.raises(SceneError, match="deep.toml: tables or arrays nested too deeply"):
        load_scene(deep)


def test_scene_from_toml_names_and_overrides():
    scene = scene_from_toml(MINIMAL, name="mine", source="here.toml")
    assert scene.name == "mine" and scene.source == "here.toml" and scene.toml_text == MINIMAL
    with pytest.raises(SceneError, match=r"^elsewhere: invalid value 0 for 'spacing'"):
        scene_from_toml(MINIMAL, source="here.toml", where="elsewhere", overrides={"spacing": 0})
    with pytest.raises(SceneError, match=r"^<string>: not valid TOML"):
        scene_from_toml("spacing = ")
    # With overrides the text is the effective TOML after them, headed by what was applied.
    over = scene_from_toml(MINIMAL, source="here.toml",
                           overrides={"spacing": 0.05, "fluid": {"c_s": 20.0}})
    first, rest = over.toml_text.split("\n", 1)
    assert first == "# here.toml with overrides: spacing=0.05 fluid.c_s=20.0"
    assert scene_from_toml(rest).spacing == 0.05 and scene_from_toml(rest).fluid.c_s == 20.0


def test_keyword_overrides_follow_the_mapping():
    scene = load_scene("dam_break_2d", {"fluid.c_s": 30.0}, fluid__c_s=40.0)
    assert scene.fluid.c_s == 40.0
