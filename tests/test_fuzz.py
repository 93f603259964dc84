"""Time-bounded fuzz of the URDF and scenario loaders: only ``PinavoidError`` may escape.

Inputs are mutations of valid files (the shipped planar 3R URDF and the paper's scenario
files: deleted, duplicated and replaced slices, XML/TOML tokens and odd numbers spliced
in), raw bytes, and random scenario documents built from the format's own key names.
A load that succeeds must give a usable robot (finite capsules and kinematics).
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import pinavoid
from pinavoid.errors import PinavoidError
from pinavoid.robot import shipped_robots
from pinavoid.scenario import load_scenario, parse_scenario, shipped_scenarios

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=list(HealthCheck),
    phases=[Phase.explicit, Phase.reuse, Phase.generate],
)

URDF_SEED = shipped_robots()["planar_3r"].read_text()
SCENARIO_SEEDS = [p.read_text() for p in shipped_scenarios().values()]

URDF_TOKENS = [
    "<", ">", "/>", "</", '"', "'", "=", " ", "\n", "&amp;", "&bogus;", "<!--", "-->",
    "<![CDATA[x]]>", "<link", "<joint", "</joint>", "</link>", "<robot>", "</robot>",
    'name="link1"', 'name=""', 'type="prismatic"', 'type="continuous"', 'type="floating"',
    'type="fixed"', 'type="planar"', 'type="xyz"', "<parent link=\"ee\"/>", "<child link=\"base\"/>",
    '<axis xyz="0 0 0"/>', '<origin xyz="1 2"/>', '<limit lower="1" upper="-1" effort="1" velocity="1"/>',
    '<mesh filename="package://x/y.stl"/>', '<mesh filename="../../etc/passwd"/>', '<mesh filename=""/>',
    '<box size="-1 0 1"/>', '<cylinder radius="0" length="0"/>', '<sphere radius="1e309"/>',
    "nan", "inf", "-inf", "1e308", "-0", "1e-320", "0x10", "１", "\x00", "\ufeff", "é",
]  # fmt: skip

TOML_TOKENS = [
    "[", "]", "[[", "]]", "{", "}", "=", '"', "'''", ",", ".", "\n", "#", "nan", "inf", "-inf",
    "1e400", "99999999999999999999999999", "9" * 400, "-0", "true", "false", "1979-05-27", "0x1F", "[task]",
    "[robot]", "[[obstacles]]", "[solver]", "[variants.x.solver]", "[variants.x]", 'shape = "box"',
    'shape = "capsule"', "radius = -1", "dt = 0", "duration = 1e-9", 'kind = "pose"', "velocity = []",
    "q0 = []", "q0_deg = [1, 2, 3]", "waypoints = {}", "times = [1, 0]", "points = [[0]]",
    'source = "/"', 'source = "x.urdf"', "rotation = [[1, 0], [0, 1]]", "\x00", "é",
]  # fmt: skip


@st.composite
def mutated(draw, seeds: list[str], tokens: list[str]) -> str:
    """A seed text with 1-6 random edits."""
    text = draw(st.sampled_from(seeds))
    for _ in range(draw(st.integers(1, 6))):
        n = len(text)
        i = draw(st.integers(0, n))
        j = draw(st.integers(i, min(n, i + 40)))
        op = draw(st.sampled_from(["delete", "insert", "replace", "duplicate", "truncate"]))
        piece = draw(st.one_of(st.sampled_from(tokens), st.text(max_size=8)))
        if op == "delete":
            text = text[:i] + text[j:]
        elif op == "insert":
            text = text[:i] + piece + text[i:]
        elif op == "replace":
            text = text[:i] + piece + text[j:]
        elif op == "duplicate":
            text = text[:j] + text[i:j] + text[j:]
        else:
            text = text[:i]
    return text


def _check_robot(robot: pinavoid.Robot) -> None:
    for c in robot.capsules:
        assert math.isfinite(c.radius) and c.radius >= 0
        assert math.isfinite(c.half_length) and c.half_length >= 0
        assert np.all(np.isfinite(c.center_in_joint))
        assert np.all(np.isfinite(c.axis_in_joint))
    assert robot.nv >= 1
    assert robot.check_q(robot.q0).shape == (robot.nq,)


def _load_urdf_bytes(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "fuzz.urdf"
        p.write_bytes(data)
        try:
            robot = pinavoid.load_robot(p)
        except PinavoidError:
            return
        _check_robot(robot)


@FUZZ
@given(text=mutated([URDF_SEED], URDF_TOKENS))
def test_fuzz_load_robot_mutated_urdf(text):
    _load_urdf_bytes(text.encode("utf-8", "surrogatepass"))


@FUZZ
@given(data=st.binary(max_size=300))
def test_fuzz_load_robot_raw_bytes(data):
    _load_urdf_bytes(data)


@settings(FUZZ, max_examples=60)
@given(source=st.text(max_size=30))
def test_fuzz_load_robot_source_strings(source):
    """Any string as a robot source: a known robot, or a PinavoidError."""
    if "\x00" in source:
        source = source.replace("\x00", "")
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory() as d:
        os.chdir(d)  # relative names resolve in an empty folder
        try:
            pinavoid.load_robot(source)
        except PinavoidError:
            pass
        finally:
            os.chdir(cwd)


def _load_scenario_text(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "fuzz.toml"
        p.write_bytes(data)
        try:
            load_scenario(p)
        except PinavoidError:
            pass


@FUZZ
@given(text=mutated(SCENARIO_SEEDS, TOML_TOKENS))
def test_fuzz_load_scenario_mutated_toml(text):
    _load_scenario_text(text.encode("utf-8", "surrogatepass"))


@settings(FUZZ, max_examples=60)
@given(data=st.binary(max_size=200))
def test_fuzz_load_scenario_raw_bytes(data):
    _load_scenario_text(data)


KEYS = [
    "name", "description", "q0", "q0_deg", "robot", "task", "obstacles", "solver", "variants",
    "source", "ee_frame", "package_dirs", "locked_joints", "kind", "velocity", "waypoints",
    "duration", "dt", "feedback_gain", "enforce_position_limits", "times", "points", "shape",
    "radius", "length", "axis", "size", "rotation", "center", "method", "d1", "d2", "sigma0",
    "c0", "max_joint_speed", "safety_distance", "multi", "geometry", "bogus",
]  # fmt: skip

scalars = st.one_of(
    st.booleans(),
    st.integers(),
    st.sampled_from([10**400, -(10**400), 2**63, -(2**63) - 1]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=10),
    st.sampled_from(
        ["planar_3r", "planar", "position", "pose", "sphere", "box", "capsule", "pinv"]
    ),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.one_of(st.sampled_from(KEYS), st.text(max_size=5)), inner, max_size=5),
    ),
    max_leaves=20,
)


@st.composite
def documents(draw) -> dict:
    """A valid scenario document with some values replaced by random ones."""
    doc = tomllib.loads(draw(st.sampled_from(SCENARIO_SEEDS)))

    def tables(d, prefix=()):
        yield prefix, d
        for k, v in d.items():
            if isinstance(v, dict):
                yield from tables(v, prefix + (k,))
            elif isinstance(v, list):
                for i, item in enumerate(v):
                    if isinstance(item, dict):
                        yield from tables(item, prefix + (k, i))

    for _ in range(draw(st.integers(1, 4))):
        all_tables = [t for _, t in tables(doc)]
        table = draw(st.sampled_from(all_tables))
        key = draw(st.one_of(st.sampled_from(sorted(table) or KEYS), st.sampled_from(KEYS)))
        if draw(st.booleans()) and key in table:
            del table[key]
        else:
            table[key] = draw(values)
    return doc


@FUZZ
@given(doc=documents())
def test_fuzz_parse_scenario_documents(doc):
    try:
        parse_scenario(doc)
    except PinavoidError:
        pass


@settings(FUZZ, max_examples=60)
@given(doc=values)
def test_fuzz_parse_scenario_anything(doc):
    try:
        parse_scenario(doc)
    except PinavoidError:
        pass
