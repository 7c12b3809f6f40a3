"""Config: defaults, YAML loading, validation errors that name the key, the example file."""
from __future__ import annotations

from pathlib import Path

import pytest

from vidfluid_cli.config import (Config, describe_fields, example_yaml, load_config,
                                 parse_frame_range)
from vidfluid_cli.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path, text):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return p


def test_defaults():
    cfg = load_config(None)
    assert isinstance(cfg, Config)
    assert cfg.reconstruct.outlier_k == 30 and cfg.simulate.dt_max == 1e-3


def test_file_and_overrides(tmp_path):
    p = write(tmp_path, "scene:\n  bed_depth_m: 0.25\nreconstruct:\n  method: tsai-shah\n")
    cfg = load_config(p, {"reconstruct.method": "fourier", "velocity.alpha": None})
    assert cfg.scene.bed_depth_m == 0.25
    assert cfg.reconstruct.method == "fourier"  # the command line wins over the file
    assert cfg.velocity.alpha == 1.0            # None means "not given"
    assert cfg.base_dir == tmp_path.resolve()


@pytest.mark.parametrize("text, needle", [
    ("scene:\n  bed_dept_m: 1\n", "unknown key 'scene.bed_dept_m'"),
    ("colour: red\n", "unknown key 'colour'"),
    ("simulate:\n  cfl: 2.0\n", "simulate.cfl = 2.0 is out of range"),
    ("scene:\n  bed_depth_m: -1\n", "scene.bed_depth_m = -1.0 is out of range"),
    ("reconstruct:\n  method: magic\n", "reconstruct.method = 'magic' must be one of"),
    ("reconstruct:\n  outlier_k: many\n", "reconstruct.outlier_k = 'many' must be an integer"),
    ("simulate:\n  correction: 3\n", "simulate.correction = 3 must be true or false"),
    ("scene:\n  meters_per_pixel: .nan\n", "scene.meters_per_pixel = nan must be a finite"),
    ("reconstruct:\n  fill_window: 4\n", "reconstruct.fill_window = 4 must be odd"),
    ("input:\n  frames: '5:2'\n", "input.frames"),
    ("scene: [1, 2]\n", "scene must be a mapping"),
    ("a: [1\n", "not valid YAML"),
    ("mesh:\n  water_color: [0.1, 2.0, 0.1]\n",
     "mesh.water_color = [0.1, 2.0, 0.1] is out of range [0, 1]"),
])
def test_validation_names_the_key(tmp_path, text, needle):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert needle in str(e.value) and str(p) in str(e.value)


def test_frame_range():
    assert parse_frame_range("2:10") == (2, 10)
    assert parse_frame_range(":5") == (0, 5)
    assert parse_frame_range("3:") == (3, None)
    with pytest.raises(ConfigError):
        parse_frame_range("abc")


def test_example_config_is_current():
    """configs/example.yaml loads and is exactly what the defaults generate (units and help)."""
    p = ROOT / "configs" / "example.yaml"
    cfg = load_config(p)
    assert p.read_text() == example_yaml(), "regenerate configs/example.yaml (see example_yaml)"
    for key, default, _, _ in describe_fields():
        if key in ("input.path",):
            continue
        node = cfg
        for part in key.split("."):
            node = getattr(node, part)
        assert node == default, key


@pytest.mark.parametrize("key, registry", [
    ("reconstruct.method", "vidfluid_cli.vision.methods:SFS_METHODS"),
    ("velocity.method", "vidfluid_cli.vision.methods:VELOCITY_METHODS"),
    ("simulate.kernel", "vidfluid_cli.sph.kernels:KERNEL_IDS"),
    ("simulate.boundary", "vidfluid_cli.sph.solver:BOUNDARY_MODELS"),
    ("simulate.wall_pressure", "vidfluid_cli.sph.boundary_akinci2012:WALL_PRESSURE"),
    ("simulate.correct.icp_apply", "vidfluid_cli.correct.params:ICP_APPLY"),
    ("simulate.correct.merge_position", "vidfluid_cli.correct.params:MERGE_POSITIONS"),
    ("mesh.mesher", "vidfluid_cli.surface.marching:MESHERS"),
])
def test_every_registered_method_is_selectable_and_nothing_else(key, registry):
    """A new method is a module plus one registry line: config accepts it with no other edit."""
    import importlib
    module, name = registry.split(":")
    names = list(getattr(importlib.import_module(module), name))
    section, *rest = key.split(".")
    for value in names:
        cfg = load_config(None, {key: value})
        node = getattr(cfg, section)
        for part in rest:
            node = getattr(node, part)
        assert node == value
    with pytest.raises(ConfigError, match=key.split(".")[-1] + ".*must be one of"):
        load_config(None, {key: "no-such-method"})
