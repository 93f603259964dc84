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


# ----------------------------------------------------- through the CLI's error handling
#
# The run-file loader (``pinavoid play RUN --html OUT/p.html``) and the scenario parser
# (``pinavoid run FILE --out OUT --check``) get mutated inputs, in process; each call must
# end with status 0 or 2, status 2 with exactly one ``pinavoid: error:`` line and no
# traceback, and must write nothing outside OUT (and nothing at all on an error or with
# --check) — the hostile corpus's assertions (tests/test_hostile.py).


def _snapshot(root: Path) -> dict:
    snap = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        snap[str(p.relative_to(root))] = (st.st_mode, st.st_ino, st.st_size, st.st_mtime_ns)
    return snap


def _cli_checked(argv: list[str], root: Path, out: Path, may_write: set[str]) -> int:
    import contextlib
    import io

    from pinavoid import bounds
    from pinavoid.cli import main

    before = _snapshot(root)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        with bounds.override(max_record_bytes=64 << 20):
            rc = main(argv)
    text = err.getvalue()
    assert rc in (0, 2), (rc, text)
    assert "Traceback" not in text, text
    errors = [ln for ln in text.splitlines() if ln.startswith("pinavoid: error:")]
    after = _snapshot(root)
    changed = {k for k in set(before) | set(after) if before.get(k) != after.get(k)}
    if rc == 2:
        assert len(errors) == 1, text
        assert not changed, changed
    else:
        assert not errors, text
        written = {k for k in changed if not k.startswith(".")}
        assert written <= may_write, written
    return rc


_RUN_SEED: dict[str, bytes] = {}


def _run_seed() -> bytes:
    """A valid small run file (planar 3R, a sphere, 4 samples), made once."""
    if not _RUN_SEED:
        from pinavoid.simulate import Task, simulate

        robot = pinavoid.load_robot("planar_3r")
        traj = simulate(
            robot,
            Task("planar", velocity=[0.0, -0.03], duration=0.03, dt=0.01),
            np.deg2rad([60.0, -60.0, -120.0]),
            [pinavoid.Sphere((0.085, 0.05), 0.04)],
        )
        with tempfile.TemporaryDirectory() as d:
            traj.save(Path(d) / "r.npz")
            _RUN_SEED["bytes"] = (Path(d) / "r.npz").read_bytes()
    return _RUN_SEED["bytes"]


def _members(data: bytes) -> dict[str, bytes]:
    import io
    import zipfile

    with zipfile.ZipFile(io.BytesIO(data)) as z:
        return {i.filename: z.read(i) for i in z.infolist()}


def _zip(members: dict[str, bytes]) -> bytes:
    import io
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, blob in members.items():
            z.writestr(name, blob)
    return buf.getvalue()


npy_headers = st.fixed_dictionaries(
    {
        "descr": st.sampled_from(["<f8", "<i4", "|b1", "<U5", "|O", "<c16", "|V8", "<f2"]),
        "fortran_order": st.booleans(),
        "shape": st.tuples(*[st.integers(-3, 10**13)] * 2).map(lambda t: t[: 1 + t[0] % 2]),
    }
)


@st.composite
def run_files(draw) -> bytes:
    """A valid run file with structural or byte-level damage."""
    data = _run_seed()
    kinds = ["bytes", "member", "header", "drop"] + ["meta"] * 3 + ["series"] * 2
    kind = draw(st.sampled_from(kinds))
    if kind == "bytes":
        raw = bytearray(data)
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(raw) - 1))
            raw[i] = draw(st.integers(0, 255))
        if draw(st.booleans()):
            raw = raw[: draw(st.integers(0, len(raw)))]
        return bytes(raw)
    members = _members(data)
    name = draw(st.sampled_from(sorted(members)))
    if kind == "drop":
        del members[name]
    elif kind == "member":
        members[name] = draw(st.binary(max_size=200))
    elif kind == "header":
        import io

        buf = io.BytesIO()
        np.lib.format.write_array_header_1_0(buf, draw(npy_headers))
        members[name] = buf.getvalue() + draw(st.binary(max_size=64))
    elif kind == "series":
        import io

        arr = draw(
            st.sampled_from(
                [np.zeros(0), np.zeros((4, 0)), np.full(4, np.nan), np.arange(4.0)[::-1],
                 np.zeros((4, 3, 3)), np.array(["x"] * 4), np.full(4, 7, dtype=np.int8),
                 np.zeros((5, 3)), np.array(1.0)]
            )
        )  # fmt: skip
        buf = io.BytesIO()
        np.lib.format.write_array(buf, arr, allow_pickle=False)
        key_members = ["t.npy", "q.npy", "mode.npy", "obstacle_pos.npy", "ee.npy"]
        others = sorted(m for m in members if m != "meta.npy")
        members[draw(st.sampled_from(key_members + others))] = buf.getvalue()
    else:  # meta: a random value at a random key of the JSON document
        import io
        import json

        meta = json.loads(str(np.lib.format.read_array(io.BytesIO(members["meta.npy"]))))
        keys = ["robot", "robot.source", "robot.ee_frame", "robot.locked_joints", "obstacles"]
        keys += ["obstacles.0", "obstacles.0.motion", "obstacles.0.motion.kind", "options"]
        keys += ["options.d1", "task", "format", *sorted(meta)]
        key = draw(st.sampled_from(keys))
        value = draw(values.filter(lambda v: not isinstance(v, float) or math.isfinite(v)))
        target, last = meta, key
        if "." in key:
            parts = key.split(".")
            try:
                for p in parts[:-1]:
                    target = target[int(p)] if isinstance(target, list) else target[p]
            except (KeyError, IndexError, TypeError):
                target = meta
            last = parts[-1]
        if isinstance(target, dict):
            target[last] = value
        buf = io.BytesIO()
        np.lib.format.write_array(buf, np.array(json.dumps(meta, default=str)))
        members["meta.npy"] = buf.getvalue()
    return _zip(members)


@settings(FUZZ, max_examples=200)
@given(data=run_files())
def test_fuzz_run_file_through_the_cli(data):
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        (root / "run.npz").write_bytes(data)
        out = root / "out"
        argv = ["play", str(root / "run.npz"), "--html", str(out / "p.html")]
        _cli_checked(argv, root, out, {"out", "out/p.html"})


PLANAR_SEEDS = [p.read_text() for n, p in shipped_scenarios().items() if n.startswith("paper_")]


@settings(FUZZ, max_examples=100)
@given(text=mutated(PLANAR_SEEDS, TOML_TOKENS))
def test_fuzz_scenario_through_the_cli(text):
    """Mutated planar scenarios (the 3R loads in milliseconds, so --check stays cheap)."""
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        (root / "s.toml").write_bytes(text.encode("utf-8", "surrogatepass"))
        out = root / "out"
        _cli_checked(["run", str(root / "s.toml"), "--out", str(out), "--check"], root, out, set())
