"""GraspIt! eigengrasp files: reading, writing, round trip, malformed input and the linear maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sshc.synergy.base import Box
from sshc.synergy.eigengrasp import (
    HUMAN_HAND_JOINT_NAMES,
    HUMAN_HAND_RANGES_DEG,
    HUMAN_HAND_RANGES_RAD,
    EigenGraspFormatError,
    EigenGraspSet,
    eigengrasp_synergy,
    human_hand_limits_box,
    read_eigengrasps,
    write_eigengrasps,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
EG_FILES = ("graspit_human_eigen.xml", "graspit_human_eigen_cgdb.xml")
FIELDS = ("origin", "directions", "eigenvalues", "limits")


@pytest.fixture(scope="module")
def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.skip(f"reference data not found at {DATA}")
    return DATA


def _same(a: EigenGraspSet, b: EigenGraspSet) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in FIELDS)


def _dims(values: list[float] | np.ndarray, pad: str = "") -> str:
    return "<DimVals " + " ".join(f'd{i}="{v}{pad}"' for i, v in enumerate(values)) + "/>"


def test_reads_the_hand_designed_eigengrasps(data_dir: Path) -> None:
    eg = read_eigengrasps(data_dir / "graspit_human_eigen.xml")
    assert (eg.n_grasps, eg.n_dims) == (2, 20)
    assert eg.eigenvalues.tolist() == [0.51, 0.25]
    assert eg.limits.tolist() == [[-4.0, 4.0], [-4.0, 4.0]]
    assert eg.directions[0, :4].tolist() == [-1.0, 1.0, 0.3, 0.15]
    assert eg.origin[0] == 0.131492 and eg.origin[19] == 0.315313


def test_reads_the_cyberglove_eigengrasps_with_stray_whitespace(data_dir: Path) -> None:
    eg = read_eigengrasps(data_dir / "graspit_human_eigen_cgdb.xml")
    assert (eg.n_grasps, eg.n_dims) == (6, 20)
    assert eg.directions[1, 8] == -0.085612  # written as "-0.085612 " in the file
    assert np.all(np.isnan(eg.limits))  # the only <Limits> is commented out
    assert eg.eigenvalues.tolist() == [0.0] * 6
    # PCA directions: unit length and mutually orthogonal to the file's precision.
    gram = eg.directions @ eg.directions.T
    assert np.allclose(gram, np.eye(6), atol=2e-3)


@pytest.mark.parametrize("filename", EG_FILES)
def test_write_then_read_gives_identical_arrays(data_dir: Path, filename: str, tmp_path: Path) -> None:
    eg = read_eigengrasps(data_dir / filename)
    text = write_eigengrasps(eg, tmp_path / "out.xml")
    assert (tmp_path / "out.xml").read_text(encoding="utf-8") == text
    assert _same(read_eigengrasps(text), eg)
    assert _same(read_eigengrasps(tmp_path / "out.xml"), eg)


def test_round_trip_of_random_values_with_missing_fields() -> None:
    rng = np.random.default_rng(3)
    eg = EigenGraspSet(
        origin=rng.normal(size=7) * 1e-3,
        directions=rng.normal(size=(4, 7)) * np.array([1e-20, 1.0, 1e5, 3.0])[:, None],
        eigenvalues=np.array([np.nan, 1.0 / 3.0, 2.5e-17, np.nan]),
        limits=np.array([[np.nan, np.nan], [-0.1, 2.0 / 3.0], [np.nan, np.nan], [0.0, 0.0]]),
    )
    again = read_eigengrasps(write_eigengrasps(eg))
    assert _same(again, eg)
    assert _same(read_eigengrasps(write_eigengrasps(again)), eg)


def test_empty_or_missing_origin_means_zeros() -> None:
    eg_text = f"<EG>{_dims([1.0, 2.0, 3.0])}</EG>"
    for origin in ("<ORIGIN></ORIGIN>", "<ORIGIN><EigenValue value='0'/></ORIGIN>", ""):
        eg = read_eigengrasps(f'<EigenGrasps dimensions=" 3 ">{eg_text}{origin}</EigenGrasps>')
        assert eg.origin.tolist() == [0.0, 0.0, 0.0]
        assert np.isnan(eg.eigenvalues[0]) and np.all(np.isnan(eg.limits))


def test_stray_whitespace_in_every_attribute() -> None:
    text = (
        '<EigenGrasps dimensions=" 2 "><EG><EigenValue value=" 0.5 "/><Limits min=" -1 " max="2 "/>'
        f"{_dims([0.25, -0.5], pad=' ')}</EG><ORIGIN>{_dims([1.0, 2.0], pad='  ')}</ORIGIN></EigenGrasps>"
    )
    eg = read_eigengrasps(text)
    assert eg.directions.tolist() == [[0.25, -0.5]]
    assert eg.origin.tolist() == [1.0, 2.0]
    assert eg.eigenvalues.tolist() == [0.5] and eg.limits.tolist() == [[-1.0, 2.0]]


@pytest.mark.parametrize(
    ("body", "part"),
    [
        (f"<EG>{_dims([1.0, 2.0])}</EG>", "<EG> #0 <DimVals>: missing d2"),
        (f"<EG>{_dims([1.0, 2.0, 3.0, 4.0])}</EG>", "unexpected attribute 'd3'"),
        ('<EG><DimVals d0="1" d1="x" d2="3"/></EG>', "<EG> #0 <DimVals>: d1='x' is not a number"),
        ('<EG><DimVals d0="1" d1="2" e2="3"/></EG>', "unexpected attribute 'e2'"),
        ("<EG></EG>", "<EG> #0: missing <DimVals>"),
        (f"<EG>{_dims([1, 2, 3])}{_dims([1, 2, 3])}</EG>", "more than one <DimVals>"),
        (f"<EG>{_dims([1, 2, 3])}<Limits min='0'/></EG>", "needs both min and max"),
        (f"<EG>{_dims([1, 2, 3])}<Limits min='2' max='1'/></EG>", "min=2.0 > max=1.0"),
        (f"<EG>{_dims([1, 2, 3])}<EigenValue value='big'/></EG>", "value='big' is not a number"),
        (
            f"<EG>{_dims([1, 2, 3])}</EG><EG>{_dims([1, 2, 'inf'])}</EG>",
            "<EG> #1 <DimVals>: d2='inf' is not finite",
        ),
        (f"<EG>{_dims([1, 2, 3])}</EG><ORIGIN>{_dims([1, 2])}</ORIGIN>", "<ORIGIN> <DimVals>: missing d2"),
        ("", "no <EG>"),
    ],
)
def test_malformed_eigengrasps_raise(body: str, part: str) -> None:
    with pytest.raises(EigenGraspFormatError) as info:
        read_eigengrasps(f'<EigenGrasps dimensions="3">{body}</EigenGrasps>')
    assert part in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("xml", "part"),
    [
        ("<EigenGrasps dimensions='3'><EG>", "not well-formed"),
        ("<Grasps/>", "root element is <Grasps>"),
        ("<EigenGrasps/>", "dimensions=None is not an integer"),
        ("<EigenGrasps dimensions='2.5'/>", "dimensions='2.5' is not an integer"),
        ("<EigenGrasps dimensions='0'/>", "must be >= 1"),
    ],
)
def test_malformed_document_raises(xml: str, part: str) -> None:
    with pytest.raises(EigenGraspFormatError, match=part.replace("(", r"\(")):
        read_eigengrasps(xml)


def test_human_hand_constants() -> None:
    assert len(HUMAN_HAND_JOINT_NAMES) == len(set(HUMAN_HAND_JOINT_NAMES)) == 20
    assert HUMAN_HAND_JOINT_NAMES[0] == "index_abd" and HUMAN_HAND_JOINT_NAMES[15] == "little_dip"
    assert HUMAN_HAND_RANGES_DEG[12] == (-30.0, 30.0) and HUMAN_HAND_RANGES_DEG[19] == (0.0, 100.0)
    assert np.allclose(HUMAN_HAND_RANGES_RAD, np.deg2rad(HUMAN_HAND_RANGES_DEG), rtol=0, atol=1e-15)
    box = human_hand_limits_box()
    assert box.dim == 20 and np.allclose(box.upper[17], np.deg2rad(25.0))


def test_synergy_from_file_limits(data_dir: Path) -> None:
    eg = read_eigengrasps(data_dir / "graspit_human_eigen.xml")
    g = eigengrasp_synergy(eg, 2)
    assert (g.n_controls, g.n_joints) == (2, 20)
    assert g.control_box.lower.tolist() == [-4.0, -4.0] and g.control_box.upper.tolist() == [4.0, 4.0]
    assert g.joint_names == HUMAN_HAND_JOINT_NAMES
    a = np.array([0.7, -1.3])
    assert np.allclose(g(a), eg.origin + a[0] * eg.directions[0] + a[1] * eg.directions[1], atol=1e-15)
    assert np.array_equal(g.jacobian(a), eg.directions[:2].T)
    one = eigengrasp_synergy(eg, 1)
    assert one.n_controls == 1
    for bad in (0, 3):
        with pytest.raises(ValueError, match=r"n_dims: must be in 1\.\.2"):
            eigengrasp_synergy(eg, bad)


def test_default_amplitude_boxes(data_dir: Path) -> None:
    eg = read_eigengrasps(data_dir / "graspit_human_eigen_cgdb.xml")
    joints = human_hand_limits_box()
    proj = eigengrasp_synergy(eg, 6)
    lo, hi = proj.control_box.lower, proj.control_box.upper
    assert np.all(lo < 0.0) and np.all(hi > 0.0)
    # Every posture within the joint limits projects into the box; the box's corners are attained.
    rng = np.random.default_rng(4)
    q = rng.uniform(joints.lower, joints.upper, (2000, 20))
    norms = np.sum(eg.directions**2, axis=1)
    amps = (q - eg.origin) @ eg.directions.T / norms
    assert np.all(amps >= lo - 1e-12) and np.all(amps <= hi + 1e-12)
    corner = np.where(eg.directions[0] > 0, joints.upper, joints.lower)
    assert np.isclose((corner - eg.origin) @ eg.directions[0] / norms[0], hi[0])
    reach = eigengrasp_synergy(eg, 6, default_amplitude_box="reach")
    for i in range(6):
        for end in (reach.control_box.lower[i], reach.control_box.upper[i]):
            posture = eg.origin + end * eg.directions[i]
            assert joints.contains(posture, tol=1e-12)
            assert not joints.contains(eg.origin + 1.01 * end * eg.directions[i])
    fixed = eigengrasp_synergy(eg, 3, default_amplitude_box=(-2.0, 1.5))
    assert fixed.control_box.lower.tolist() == [-2.0] * 3 and fixed.control_box.upper.tolist() == [1.5] * 3
    with pytest.raises(ValueError, match="default_amplitude_box"):
        eigengrasp_synergy(eg, 2, default_amplitude_box=(1.0, -1.0))


def test_other_dimensions_need_a_joint_box() -> None:
    eg = EigenGraspSet(np.zeros(3), np.eye(3)[:2], np.full(2, np.nan), np.full((2, 2), np.nan))
    with pytest.raises(ValueError, match="joint_limits_box: required"):
        eigengrasp_synergy(eg, 2)
    g = eigengrasp_synergy(eg, 2, joint_limits_box=Box.uniform(3, -1.0, 2.0))
    assert g.control_box.lower.tolist() == [-1.0, -1.0] and g.control_box.upper.tolist() == [2.0, 2.0]
    assert g.joint_names == ("q0", "q1", "q2")
    with pytest.raises(ValueError, match="limits"):
        EigenGraspSet(np.zeros(3), np.eye(3)[:2], np.zeros(2), np.array([[0.0, np.nan], [0.0, 1.0]]))


def test_load_synergy_dispatches_on_the_root_element(data_dir: Path, tmp_path: Path) -> None:
    from sshc.synergy.files import load_synergy
    from sshc.synergy.roc import CombinedRocSynergy, RocSynergy

    eg = load_synergy(data_dir / "graspit_human_eigen_cgdb.xml", dims=3)
    assert (eg.n_controls, eg.n_joints) == (3, 20)
    assert load_synergy(data_dir / "graspit_human_eigen.xml").n_controls == 2
    roc = load_synergy(data_dir / "mpl_gen3_roc.xml", table="Power Grasp", interpolation="pchip")
    assert isinstance(roc, RocSynergy) and roc.interpolation == "pchip"
    both = load_synergy(data_dir / "vmpl_roc.xml", table=["Index", "Thumb"])
    assert isinstance(both, CombinedRocSynergy) and both.table_names == ("Index", "Thumb")
    with pytest.raises(ValueError, match="choose a table"):
        load_synergy(data_dir / "mpl_gen3_roc.xml")
    with pytest.raises(ValueError, match="no ROC table named"):
        load_synergy(data_dir / "mpl_gen3_roc.xml", table="Fist")
    with pytest.raises(ValueError, match="dims applies"):
        load_synergy(data_dir / "mpl_gen3_roc.xml", table="Index", dims=2)
    other = tmp_path / "other.xml"
    other.write_text("<hand/>", encoding="utf-8")
    with pytest.raises(ValueError, match="unknown root element <hand>"):
        load_synergy(other)
