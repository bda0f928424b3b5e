"""The shared config reader (io/config.py): commented YAML -> nested frozen dataclass, and the stages that use it."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest
import yaml

from shapo_cli.errors import ShapoError
from shapo_cli.io.config import config_from_mapping, config_to_mapping, load_config, nearest, read_config_file


@dataclass(frozen=True)
class _Inner:
    width: int = 4
    sizes: tuple[int, ...] = (1, 2)
    table: dict[str, tuple[float, float]] = field(default_factory=lambda: {"a": (0.0, 1.0), "b": (1.0, 2.0)})

    def __post_init__(self) -> None:
        if self.width < 1:
            raise ShapoError("width must be >= 1")


@dataclass(frozen=True)
class _Outer:
    name: str = "x"
    focal: float | None = None
    inner: _Inner = field(default_factory=_Inner)


def test_nested_sections_tuples_dicts_and_round_trip(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text(
        "# a comment\nname: y  # trailing comment\ninner:\n  sizes: [3, 4, 5]\n  table: {b: [5, 6]}\n"
    )
    cfg = load_config(_Outer, f)
    assert cfg.name == "y" and cfg.inner.sizes == (3, 4, 5) and cfg.inner.width == 4
    assert cfg.inner.table == {"a": (0.0, 1.0), "b": (5, 6)}  # merged key by key, lists become tuples
    assert config_from_mapping(_Outer, {"focal": 2.5}, "here").focal == 2.5
    assert (
        config_from_mapping(_Outer, {"inner": None}, "here") == _Outer()
    )  # an empty section changes nothing
    assert load_config(_Outer, None) == _Outer()
    dumped = tmp_path / "d.yaml"
    dumped.write_text(yaml.safe_dump(config_to_mapping(cfg)))
    assert load_config(_Outer, dumped) == cfg
    base = _Outer(name="base")
    assert config_from_mapping(_Outer, {"inner": {"width": 9}}, "here", base) == _Outer(
        "base", None, _Inner(9)
    )


def test_errors_name_the_file_the_key_and_the_nearest_key(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("inner:\n  widht: 3\n")
    with pytest.raises(
        ShapoError, match=r"c.yaml: unknown option 'inner.widht'; did you mean 'inner.width'\?"
    ):
        load_config(_Outer, f)
    f.write_text("zzz: 3\n")
    with pytest.raises(ShapoError, match=r"unknown option 'zzz'; expected one of name, focal, inner"):
        load_config(_Outer, f)
    f.write_text("inner: 3\n")
    with pytest.raises(ShapoError, match="inner: expected a mapping"):
        load_config(_Outer, f)
    f.write_text("inner:\n  width: 0\n")
    with pytest.raises(ShapoError, match="width must be >= 1"):  # the dataclass's own checks run
        load_config(_Outer, f)
    f.write_text("[1, 2]\n")
    with pytest.raises(ShapoError, match="expected a mapping of config options, got list"):
        read_config_file(f)
    f.write_text("a: [1\n")
    with pytest.raises(ShapoError, match="c.yaml: cannot read config") as info:
        read_config_file(f)
    assert "\n" not in str(info.value)
    with pytest.raises(ShapoError, match="cannot read config"):
        read_config_file(tmp_path / "missing.yaml")
    f.write_text("")
    assert read_config_file(f) == {}
    f.write_text("!!python/object/apply:os.system ['true']\n")  # files never run code
    with pytest.raises(ShapoError, match="cannot read"):
        read_config_file(f)


def test_retired_and_dropped_keys():
    with pytest.raises(ShapoError, match=r"here: option 'inner.old' was removed; use new"):
        config_from_mapping(_Outer, {"inner": {"old": 1}}, "here", retired={"inner.old": "use new"})
    assert config_from_mapping(_Outer, {"inner": {"old": 1}}, "here", drop={"inner.old"}) == _Outer()
    assert nearest("iteratons", ["iterations", "patience"]) == "iterations"
    assert nearest("qqq", ["iterations", "patience"]) is None


def test_every_stage_reads_its_config_with_the_shared_reader(tmp_path):
    from shapo_cli.detect.config import load_detect_config
    from shapo_cli.prior.config import PRESETS, config_from_dict, config_to_dict
    from shapo_cli.synth.config import load_synth_config

    f = tmp_path / "d.yaml"
    f.write_text("model:\n  blocks: [2, 2, 2, 2]\ndecode:\n  min_distnce: 2\n")
    with pytest.raises(ShapoError, match=r"d.yaml: unknown option 'decode.min_distnce'; did you mean"):
        load_detect_config("tiny", f)
    f.write_text("model:\n  blocks: [2, 2, 2, 2]\naugment:\ntrain:\n  lr: 0.01\n")
    cfg = load_detect_config("tiny", f)
    assert cfg.model.blocks == (2, 2, 2, 2) and cfg.model.width == 8 and cfg.train.lr == 0.01
    f.write_text("augment:\n  scale_range: [0.8, 1.25]\n")
    with pytest.raises(ShapoError, match="left off"):
        load_detect_config("default", f)
    assert config_from_dict(config_to_dict(PRESETS["paper"])) == PRESETS["paper"]
    with pytest.raises(ShapoError, match=r"prior config: unknown option 'sdf.widht'"):
        config_from_dict({"sdf": {"widht": 3}})
    s = tmp_path / "s.yaml"
    s.write_text("scale_ranges:\n  mug: [0.1, 0.2]\nintrinsics:\n  fx: 500.0\n")
    syn = load_synth_config(s)
    assert syn.scale_ranges["mug"] == (0.1, 0.2) and syn.scale_ranges["bottle"] == (0.20, 0.34)
    assert syn.intrinsics.fx == 500.0 and syn.intrinsics.width == 640
