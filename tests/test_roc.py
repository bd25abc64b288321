"""ROC tables: reader, MiniVIE interpolation, one-sided Jacobians, malformed files, MPL joint table."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from sshc.synergy.mpl import (
    MPL_HAND_JOINT_NAMES,
    MPL_HAND_LIMITS_DEG,
    MPL_HAND_LIMITS_RAD,
    mpl_hand_limits_box,
    read_joint_limits_csv,
)
from sshc.synergy.roc import (
    CombinedRocSynergy,
    RocFormatError,
    RocSynergy,
    RocTable,
    joints_outside_limits,
    read_roc_tables,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
ROC_FILES = ("mpl_gen3_roc.xml", "vmpl_roc.xml")


@pytest.fixture(scope="module")
def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.skip(f"reference data not found at {DATA}")
    return DATA


def _plain_tables(path: Path) -> list[tuple[str, list[int], list[float], list[list[float]]]]:
    """The tables of a ROC file, parsed without the package: (name, joint ids, waypoints, angles)."""
    out = []
    for table in ET.parse(path).getroot().iter("table"):
        joints = [int(t) for t in table.findtext("joints", "").split(",")]
        points = table.findall("waypoint")
        waypoints = [float(p.attrib["index"]) for p in points]
        angles = [[float(t) for t in p.findtext("angles", "").split(",")] for p in points]
        out.append((table.findtext("name", ""), joints, waypoints, angles))
    return out


def _minivie_rule(x: float, waypoints: list[float], column: list[float]) -> float:
    """Linear interpolation between the waypoints around x; constant beyond the first and last."""
    if x <= waypoints[0]:
        return column[0]
    if x >= waypoints[-1]:
        return column[-1]
    for i in range(len(waypoints) - 1):
        lo, hi = waypoints[i], waypoints[i + 1]
        if lo <= x <= hi:
            t = (x - lo) / (hi - lo)
            return column[i] + t * (column[i + 1] - column[i])
    raise AssertionError("unreachable")


@pytest.mark.parametrize("filename", ROC_FILES)
def test_linear_map_matches_minivie_rule_on_every_table(data_dir: Path, filename: str) -> None:
    tables = read_roc_tables(data_dir / filename)
    plain = _plain_tables(data_dir / filename)
    assert len(tables) == len(plain) == 17
    assert sorted(t.id for t in tables.values()) == list(range(17))
    rng = np.random.default_rng(1)
    for name, joints, waypoints, angles in plain:
        g = RocSynergy(tables[name])
        positions = np.concatenate([rng.uniform(0.0, 1.0, 1000), waypoints, [0.0, 1.0, -0.3, 1.7]])
        batch = g.evaluate_batch(positions[:, None])
        for x, q_batch in zip(positions, batch, strict=True):
            q = g(np.array([x]))
            assert np.array_equal(q, q_batch)
            for col, joint_id in enumerate(joints):
                expected = _minivie_rule(float(x), waypoints, [row[col] for row in angles])
                assert abs(q[joint_id - 8] - expected) <= 1e-12, (name, x, joint_id)


@pytest.mark.parametrize("filename", ROC_FILES)
def test_linear_map_gives_numpy_interp_bit_for_bit(data_dir: Path, filename: str) -> None:
    # The map interpolates all joints in one segment search; numpy.interp per joint is its oracle.
    rng = np.random.default_rng(5)
    for table in read_roc_tables(data_dir / filename).values():
        g = RocSynergy(table)
        positions = np.concatenate([rng.uniform(-0.2, 1.2, 500), table.waypoints, [0.0, 1.0]])
        batch = g.evaluate_batch(positions[:, None])
        clamped = np.clip(positions, max(0.0, table.waypoints[0]), min(1.0, table.waypoints[-1]))
        for col, joint_id in enumerate(table.joint_ids):
            expected = np.interp(clamped, table.waypoints, table.angles[:, col])
            assert np.array_equal(batch[:, joint_id - 8], expected), (table.name, joint_id)


def test_reader_accepts_path_text_and_bytes(data_dir: Path) -> None:
    path = data_dir / "mpl_gen3_roc.xml"
    text = path.read_text(encoding="utf-8")
    from_path, from_str = read_roc_tables(path), read_roc_tables(str(path))
    from_text, from_bytes = read_roc_tables(text), read_roc_tables(text.encode("utf-8"))
    for other in (from_str, from_text, from_bytes):
        assert list(other) == list(from_path)
        for name, table in from_path.items():
            assert np.array_equal(other[name].angles, table.angles)
            assert np.array_equal(other[name].waypoints, table.waypoints)
    spherical = from_path["Spherical Grasp"]
    assert spherical.joint_ids == tuple(range(8, 28))
    assert spherical.waypoints.tolist() == [0.0, 0.3, 0.4, 1.0]
    assert spherical.angles.shape == (4, 20)
    assert not spherical.angles.flags.writeable


def _forward(g: RocSynergy, x: float, h: float = 1e-7) -> np.ndarray:
    return (g(np.array([x + h])) - g(np.array([x]))) / h


def _backward(g: RocSynergy, x: float, h: float = 1e-7) -> np.ndarray:
    return (g(np.array([x])) - g(np.array([x - h]))) / h


@pytest.mark.parametrize("filename", ROC_FILES)
def test_linear_jacobian_is_the_documented_one_sided_derivative(data_dir: Path, filename: str) -> None:
    for table in read_roc_tables(data_dir / filename).values():
        g = RocSynergy(table)
        w = table.waypoints
        for x in w[:-1]:  # right-hand slope at every waypoint below the last
            assert np.allclose(g.jacobian(np.array([x]))[:, 0], _forward(g, float(x)), atol=1e-6)
        assert np.allclose(g.jacobian(np.array([1.0]))[:, 0], _backward(g, 1.0), atol=1e-6)
        mids = 0.5 * (w[:-1] + w[1:])
        for x in mids:
            central = (g(np.array([x + 1e-6])) - g(np.array([x - 1e-6]))) / 2e-6
            assert np.allclose(g.jacobian(np.array([x]))[:, 0], central, atol=1e-6)
        # Joints that do not move on a segment have an exactly zero derivative there.
        for i, x in enumerate(mids):
            flat = table.angles[i + 1] == table.angles[i]
            cols = np.array(table.joint_ids)[flat] - 8
            assert np.all(g.jacobian(np.array([x]))[cols, 0] == 0.0)
            assert np.all(g.jacobian(np.array([w[i]]))[cols, 0] == 0.0)
        for x in (-0.5, 1.5):
            assert np.all(g.jacobian(np.array([x])) == 0.0)
        assert np.array_equal(g(np.array([-0.5])), g(np.array([0.0])))
        assert np.array_equal(g(np.array([1.5])), g(np.array([1.0])))


def test_flat_stretch_of_spherical_grasp_uses_the_right_side(data_dir: Path) -> None:
    g = RocSynergy(read_roc_tables(data_dir / "mpl_gen3_roc.xml")["Spherical Grasp"])
    # Flat on [0.3, 0.4]: at 0.3 the right-hand slope is 0 although the left-hand one is not.
    assert np.all(g.jacobian(np.array([0.3])) == 0.0)
    assert np.all(g.jacobian(np.array([0.35])) == 0.0)
    assert np.max(np.abs(_backward(g, 0.3))) > 0.5
    # At 0.4 the right-hand slope is that of the last segment, not the flat one on the left.
    right = g.jacobian(np.array([0.4]))[:, 0]
    assert np.max(np.abs(right)) > 0.5
    assert np.allclose(right, _forward(g, 0.4), atol=1e-6)
    assert np.allclose(_backward(g, 0.4), 0.0, atol=1e-6)


def test_pchip_interpolates_waypoints_with_continuous_jacobian(data_dir: Path) -> None:
    for table in read_roc_tables(data_dir / "vmpl_roc.xml").values():
        g = RocSynergy(table, interpolation="pchip")
        lin = RocSynergy(table)
        for x in table.waypoints:
            assert np.allclose(g(np.array([x])), lin(np.array([x])), atol=1e-12)
        for x in table.waypoints[1:-1]:
            left, right = g.jacobian(np.array([x - 1e-9])), g.jacobian(np.array([x + 1e-9]))
            assert np.allclose(left, right, atol=1e-6)
        for x in np.linspace(0.05, 0.95, 7):
            central = (g(np.array([x + 1e-6])) - g(np.array([x - 1e-6]))) / 2e-6
            assert np.allclose(g.jacobian(np.array([x]))[:, 0], central, atol=1e-6)
        # Shape preserving: no joint leaves the range of its waypoint values.
        q = g.evaluate_batch(np.linspace(0.0, 1.0, 201)[:, None])
        full = lin.evaluate_batch(table.waypoints[:, None])
        assert np.all(q >= full.min(axis=0) - 1e-12)
        assert np.all(q <= full.max(axis=0) + 1e-12)


def test_combined_map_superposes_deviations_from_the_open_posture(data_dir: Path) -> None:
    tables = read_roc_tables(data_dir / "mpl_gen3_roc.xml")
    names = ["Power Grasp", "Index", "Thumb"]
    g = CombinedRocSynergy.from_names(tables, names)
    singles = [RocSynergy(tables[n]) for n in names]
    assert g.n_controls == 3 and g.n_joints == 20 and g.joint_names == MPL_HAND_JOINT_NAMES
    assert g.control_box.lower.tolist() == [0.0] * 3 and g.control_box.upper.tolist() == [1.0] * 3
    assert np.array_equal(g(np.zeros(3)), singles[0](np.zeros(1)))
    assert np.array_equal(g.open_posture, singles[0](np.zeros(1)))
    rng = np.random.default_rng(2)
    for p in rng.uniform(0.0, 1.0, (20, 3)):
        expected = g.open_posture + sum(s(p[i : i + 1]) - g.open_posture for i, s in enumerate(singles))
        assert np.allclose(g(p), expected, atol=1e-14)
        jac = g.jacobian(p)
        assert jac.shape == (20, 3)
        for i, s in enumerate(singles):
            assert np.array_equal(jac[:, i], s.jacobian(p[i : i + 1])[:, 0])
    assert np.allclose(g.evaluate_batch(rng.uniform(0, 1, (5, 3))).shape, (5, 20))
    with pytest.raises(KeyError, match="Nope"):
        CombinedRocSynergy.from_names(tables, ["Nope"])


def test_limit_report_names_the_joints_outside(data_dir: Path) -> None:
    tables = read_roc_tables(data_dir / "mpl_gen3_roc.xml")
    g = CombinedRocSynergy.from_names(tables, ["Power Grasp", "Index"])
    assert g.joints_outside_limits([0.0, 0.0]) == {}
    report = g.joints_outside_limits([1.0, 1.0])
    assert "INDEX_MCP" in report and report["INDEX_MCP"] > 0.0
    q = g(np.array([1.0, 1.0]))
    lim = g.joint_limits
    for name, excess in report.items():
        i = MPL_HAND_JOINT_NAMES.index(name)
        bound = lim.upper[i] if excess > 0 else lim.lower[i]
        assert math.isclose(q[i] - bound, excess)
    assert not g.joint_limits.contains(q)  # G itself is not clipped
    inside = mpl_hand_limits_box().clip(q)
    assert joints_outside_limits(g, inside) == {}
    assert set(joints_outside_limits(g, q, tol=10.0)) == set()


def test_mpl_joint_table_matches_the_constants(data_dir: Path) -> None:
    table = read_joint_limits_csv(data_dir / "mpl_joints.csv")
    assert len(table.names) == 27 and table.names[0] == "SHOULDER_FE"
    hand = table.hand()
    assert hand.names == MPL_HAND_JOINT_NAMES
    assert np.array_equal(np.column_stack([hand.lower_deg, hand.upper_deg]), np.array(MPL_HAND_LIMITS_DEG))
    assert np.allclose(np.array(MPL_HAND_LIMITS_RAD), np.deg2rad(MPL_HAND_LIMITS_DEG), rtol=0, atol=1e-15)
    assert np.allclose(hand.box().upper, mpl_hand_limits_box().upper)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("index,name,min_deg\n0,A,1\n", "lacks column"),
        ("index,name,min_deg,max_deg\n0,A,1\n", "line 2: 3 fields"),
        ("index,name,min_deg,max_deg\n0,A,x,2\n", "line 2 (A): min_deg 'x' is not a number"),
        ("index,name,min_deg,max_deg\n1,A,1,2\n", "line 2: index 1 out of sequence"),
        ("index,name,min_deg,max_deg\n0,A,1,2\n1,A,1,2\n", "line 3: duplicate joint name 'A'"),
        ("index,name,min_deg,max_deg\n0,A,3,2\n", "min_deg 3.0 > max_deg 2.0"),
        ("index,name,min_deg,max_deg\n0,A,nan,2\n", "not finite"),
    ],
)
def test_mpl_joint_table_errors(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_joint_limits_csv(text)


# --- malformed ROC files -------------------------------------------------------------------------

GOOD_ANGLES = {"0.0": "0.1,0.2,0.3", "0.5": "0.4,0.5,0.6", "1.0": "0.7,0.8,0.9"}


def _doc(*tables: str) -> str:
    return '<?xml version="1.0"?>\n<roc_tables>\n' + "\n".join(tables) + "\n</roc_tables>\n"


def _table(
    name: str | None = "Test Grasp",
    table_id: str | None = "0",
    joints: str | None = "8,9,10",
    points: list[tuple[str | None, str | None]] | None = None,
) -> str:
    parts = ["<table>"]
    if table_id is not None:
        parts.append(f"<id>{table_id}</id>")
    if name is not None:
        parts.append(f"<name>{name}</name>")
    if joints is not None:
        parts.append(f"<joints>{joints}</joints>")
    for index, angles in points if points is not None else list(GOOD_ANGLES.items()):
        attr = "" if index is None else f' index="{index}"'
        body = "" if angles is None else f"<angles>{angles}</angles>"
        parts.append(f"<waypoint{attr}>{body}<impedance>-1,-1,-1</impedance></waypoint>")
    parts.append("</table>")
    return "\n".join(parts)


def _points(**changes: str | None) -> list[tuple[str | None, str | None]]:
    return [("0.0", "0.1,0.2,0.3"), ("0.5", changes.get("mid", "0.4,0.5,0.6")), ("1.0", "0.7,0.8,0.9")]


MALFORMED = [
    (
        "unsorted",
        _table(points=[("0.0", "1,2,3"), ("0.6", "1,2,3"), ("0.3", "1,2,3")]),
        ["'Test Grasp'", "waypoint #2", "not sorted"],
    ),
    (
        "duplicate",
        _table(points=[("0.0", "1,2,3"), ("0.5", "1,2,3"), ("0.5", "1,2,3")]),
        ["'Test Grasp'", "waypoint #2", "duplicate index"],
    ),
    (
        "too few angles",
        _table(points=_points(mid="0.4,0.5")),
        ["'Test Grasp'", "waypoint #1", "2 values", "lists 3"],
    ),
    ("too many angles", _table(points=_points(mid="0.4,0.5,0.6,0.7")), ["waypoint #1", "4 values"]),
    ("unknown joint id", _table(joints="8,9,28"), ["'Test Grasp'", "unknown joint ids [28]"]),
    ("arm joint id", _table(joints="7,9,10"), ["'Test Grasp'", "unknown joint ids [7]"]),
    ("repeated joint id", _table(joints="8,9,8"), ["'Test Grasp'", "repeat"]),
    (
        "non-numeric angle",
        _table(points=_points(mid="0.4,abc,0.6")),
        ["waypoint #1", "angle 1 'abc' is not a number"],
    ),
    ("nan angle", _table(points=_points(mid="0.4,nan,0.6")), ["waypoint #1", "not finite"]),
    ("empty angle", _table(points=_points(mid="0.4,,0.6")), ["waypoint #1", "angle 1 '' is not a number"]),
    (
        "non-numeric index",
        _table(points=[("0.0", "1,2,3"), ("half", "1,2,3")]),
        ["waypoint #1 (index='half')", "not a number"],
    ),
    ("index above 1", _table(points=[("0.0", "1,2,3"), ("1.5", "1,2,3")]), ["waypoint #1", "outside [0, 1]"]),
    ("missing index", _table(points=[("0.0", "1,2,3"), (None, "1,2,3")]), ["waypoint #1", "missing index"]),
    ("missing angles", _table(points=[("0.0", None)]), ["'Test Grasp'", "waypoint #0", "missing <angles>"]),
    ("empty angles", _table(points=[("0.0", "  ")]), ["waypoint #0", "empty <angles>"]),
    ("no waypoints", _table(points=[]), ["'Test Grasp'", "no <waypoint>"]),
    ("missing name", _table(name=None), ["table #1", "missing <name>"]),
    ("missing id", _table(table_id=None), ["'Test Grasp'", "missing <id>"]),
    ("non-numeric id", _table(table_id="zero"), ["'Test Grasp'", "<id> 'zero' is not an integer"]),
    ("missing joints", _table(joints=None), ["'Test Grasp'", "missing <joints>"]),
    ("non-numeric joint", _table(joints="8,x,10"), ["'Test Grasp'", "joint id 'x'"]),
]


@pytest.mark.parametrize(("case", "xml", "parts"), MALFORMED, ids=[c[0] for c in MALFORMED])
def test_malformed_table_raises_one_line_error(case: str, xml: str, parts: list[str]) -> None:
    good = _table(name="Fine Grasp", table_id="7")
    with pytest.raises(RocFormatError) as info:
        read_roc_tables(_doc(good, xml.replace("<id>0</id>", "<id>1</id>")))
    message = str(info.value)
    assert "\n" not in message, case
    for part in parts:
        assert part in message, (case, message)


@pytest.mark.parametrize(
    ("xml", "part"),
    [
        ("<roc_tables><table>", "not well-formed"),
        ("<tables></tables>", "root element is <tables>"),
        ("<roc_tables></roc_tables>", "no <table>"),
        (_doc(_table(), _table(table_id="1")), "'Test Grasp': name used by an earlier table"),
        (_doc(_table(), _table(name="Other")), "'Other': id 0 used by an earlier table"),
        (_doc(_table().replace("<name>", "<name>A</name><name>")), "more than one <name>"),
    ],
)
def test_malformed_document_raises(xml: str, part: str) -> None:
    with pytest.raises(RocFormatError, match=part.replace("[", r"\[")):
        read_roc_tables(xml)


def test_small_valid_document_and_partial_joint_list() -> None:
    tables = read_roc_tables(_doc(_table(joints="9,10,27")))
    table = tables["Test Grasp"]
    assert table.joint_ids == (9, 10, 27)
    rest = np.full(20, -0.05)
    g = RocSynergy(table, rest_posture=rest)
    q = g(np.array([0.25]))
    assert np.allclose(q[[1, 2, 19]], [0.25, 0.35, 0.45])
    assert np.allclose(table.posture(0.25), [0.25, 0.35, 0.45])
    untouched = np.setdiff1d(np.arange(20), [1, 2, 19])
    assert np.all(q[untouched] == -0.05)
    with pytest.raises(ValueError, match="interpolation"):
        RocSynergy(table, interpolation="cubic")  # type: ignore[arg-type]
    with pytest.raises(RocFormatError, match="strictly increasing"):
        RocTable(0, "x", (8,), np.array([0.5, 0.5]), np.zeros((2, 1)))
