"""solver.scene.keys: the table of scene keys, derived from the model's dataclasses; each
field's annotation gives its kind, its default whether it is required."""

from __future__ import annotations

import dataclasses
import typing

from solver.scene import Block, Domain, Fluid, Inlet, Numerics, Output, Scene, Tracers, Wall, keys
from solver.scene import model
from solver.scene.model import SCENE_KEY


def _names(cls):
    return [f.name for f in dataclasses.fields(cls)]


def _keyed(cls):
    return [f.name for f in dataclasses.fields(cls) if SCENE_KEY in f.metadata]


def test_key_table_is_derived_from_the_dataclasses():
    """Every scene key is stated once, on its dataclass field; the table follows them."""
    tables = {"fluid": Fluid, "numerics": Numerics, "domain": Domain, "inlet": Inlet,
              "tracers": Tracers, "output": Output}
    for name, cls in tables.items():
        assert list(keys.TABLES[name].keys) == _names(cls)
    # The tables and top-level keys known when this was written, in this order (keys added
    # later may sit between them).
    known = ["fluid", "numerics", "gravity", "domain", "inlet", "tracers", "output"]
    assert [t for t in keys.TABLES if t in known] == known
    assert list(keys.TABLES["gravity"].keys) == ["g"]
    assert list(keys.ARRAYS) == ["block", "wall"]
    assert list(keys.ARRAYS["block"].keys) == _names(Block)
    assert list(keys.ARRAYS["wall"].keys) == _names(Wall)
    top = ["description", "dimension", "spacing", "neighbours", "kernel", "end_time",
           "output_interval"]
    assert [k for k in keys.TOP if k in top] == top
    # Required exactly where the dataclass has no default (neighbours: by the dimension).
    fluid = keys.TABLES["fluid"].keys
    assert fluid["c_s"].required and not fluid["rho0"].required
    assert keys.TOP["spacing"].required and not keys.TOP["neighbours"].required
    assert keys.TABLES["fluid"].required and not keys.TABLES["numerics"].required
    assert keys.ARRAYS["block"].required and not keys.ARRAYS["wall"].required
    # Kinds from the annotations.
    kinds = {k: fld.kind for k, fld in keys.ARRAYS["wall"].keys.items()}
    assert {k: kinds[k] for k in ("lower", "upper", "layers", "faces")} == \
        {"lower": "vector", "upper": "vector", "layers": "int", "faces": "faces"}
    assert keys.TABLES["numerics"].keys["precision"].kind == "choice"
    assert keys.TABLES["numerics"].keys["dt"].kind == "number"
    assert keys.TABLES["domain"].keys["periodic"].kind == "bools"


def test_every_field_of_every_model_dataclass_is_in_the_table():
    """Every keyed field of Scene and of each class its tables hold has its dotted key."""
    every = set(keys.all_keys())
    hints = typing.get_type_hints(Scene)
    for f in dataclasses.fields(Scene):
        rule = f.metadata.get(SCENE_KEY)
        if rule is None:
            assert f.name in ("name", "source", "toml_text")  # where it came from, not a key
            continue
        name = rule.toml_name or f.name
        assert name in every
        section = keys.SECTIONS.get(name)
        if section is None:
            assert name in keys.TOP and keys.TOP[name].expected == rule.expected
            continue
        assert section.attribute == f.name
        cls = rule.table or section.cls
        dotted = f"{name}.0." if section.many else f"{name}."
        assert sorted(dotted + k for k in _keyed(cls)) == \
            sorted(k for k in every if k.startswith(dotted))
        assert f.name in hints
    assert len(every) == len(set(every))


def test_top_level_names_and_all_keys():
    names = keys.top_level_names()
    assert names == list(keys.TOP) + list(keys.TABLES) + list(keys.ARRAYS)
    every = keys.all_keys()
    assert every[:len(names)] == names
    assert "fluid.c_s" in every and "block.0.upper" in every and "gravity.g" in every
    assert "block.upper" not in every and "c_s" not in every


def test_a_new_dataclass_field_is_a_key():
    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Probe:
        height: float = model.key("a number > 0 (probe height [m])", model.positive)
        every: int | None = model.key("an integer >= 1", lambda v: v >= 1, default=None)
        not_a_key: str = ""

    table = keys.keys_of(Probe)
    assert list(table) == ["height", "every"]
    assert table["height"] == keys.Key("number", "a number > 0 (probe height [m])", True,
                                       model.positive, meaning="probe height")
    assert table["every"].kind == "int" and not table["every"].required
    assert table["every"].meaning == ""  # no parenthesis, no meaning given


@dataclasses.dataclass(frozen=True, kw_only=True)
class _Probe:
    height: float = model.key("a number > 0 (probe height [m])", model.positive)


# At module level: the annotations are strings (__future__), resolved in this module.
@dataclasses.dataclass(frozen=True, kw_only=True)
class _Holder:
    probe: _Probe | None = dataclasses.field(metadata=model.section(), default=None)
    probes: tuple[_Probe, ...] = dataclasses.field(
        metadata=model.section("at least one probe", toml_name="pr"))


def test_a_new_table_and_array_are_sections():
    Probe, Holder = _Probe, _Holder
    sections = keys.sections_of(Holder)
    assert list(sections) == ["probe", "pr"]
    assert not sections["probe"].many and not sections["probe"].required
    assert sections["pr"].many and sections["pr"].required and sections["pr"].attribute == "probes"
    assert sections["pr"].cls is Probe and list(sections["pr"].keys) == ["height"]
    assert keys.keys_of(Holder) == {}  # tables are not value keys


def test_a_key_s_unit_and_meaning_come_from_its_phrase_or_its_rule():
    assert keys.unit_of("a number > 0 (speed of sound [m/s])") == "m/s"
    assert keys.unit_of("a number in [4, 1000] (target neighbour count)") == "-"
    rule = model.KeyRule("a number >= 0 (time of the ramp [s]; 0: none)")
    assert keys.meaning_of(rule) == "time of the ramp; 0: none"
    assert keys.meaning_of(model.KeyRule("true or false", meaning="a flag")) == "a flag"
    assert keys.TABLES["numerics"].keys["scheme"].meaning == "the discretisation (above)"
    assert keys.TABLES["fluid"].keys["c_s"].meaning == "speed of sound"
