"""The synergy file readers against the findings of a fuzzing pass: byte-order marks, encodings,
sizes that do not match the content, loose numbers, ambiguous attributes, parsing twice."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import sshc.synergy.xmlsource as xmlsource
from sshc.synergy.autoencoder_file import AutoencoderFileError, autoencoder_bytes, read_autoencoder
from sshc.synergy.eigengrasp import EigenGraspFormatError, read_eigengrasps
from sshc.synergy.files import load_synergy
from sshc.synergy.fit import fit_nonlinear
from sshc.synergy.parsing import parse_float, parse_int
from sshc.synergy.roc import RocFormatError, read_roc_tables


def _roc(angle: str = "0.5", name: str = "Grasp", decl: str = '<?xml version="1.0"?>') -> str:
    return (
        f"{decl}<roc_tables><table><id>1</id><name>{name}</name><joints>8,9</joints>"
        '<waypoint index="0"><angles>0,0</angles></waypoint>'
        f'<waypoint index="1"><angles>{angle},0.25</angles></waypoint></table></roc_tables>'
    )


def _eigen(dims: str = "2", attrs: str = 'd0="1" d1="0"') -> str:
    return f'<EigenGrasps dimensions="{dims}"><EG><DimVals {attrs}/></EG></EigenGrasps>'


def test_a_utf8_byte_order_mark_is_read(tmp_path: Path) -> None:
    path = tmp_path / "bom.xml"
    path.write_bytes(b"\xef\xbb\xbf" + _roc().encode())
    g = load_synergy(path, table="Grasp")
    assert g(np.ones(1))[0] == pytest.approx(0.5)
    assert "Grasp" in read_roc_tables("\ufeff" + _roc())


def test_latin1_and_utf16_files_are_decoded_by_their_declaration_or_mark(tmp_path: Path) -> None:
    latin = tmp_path / "latin.xml"
    latin.write_bytes(
        _roc(name="Griff ä", decl='<?xml version="1.0" encoding="ISO-8859-1"?>').encode("latin-1")
    )
    assert list(read_roc_tables(latin)) == ["Griff ä"]
    utf16 = tmp_path / "utf16.xml"
    utf16.write_bytes(_roc(name="Griff ä", decl='<?xml version="1.0" encoding="UTF-16"?>').encode("utf-16"))
    assert list(load_synergy(utf16, table="Griff ä").table.name) == list("Griff ä")


def test_undeclared_non_utf8_text_is_one_line_naming_the_encoding(tmp_path: Path) -> None:
    path = tmp_path / "latin.xml"
    path.write_bytes(_roc(name="Griff ä").encode("latin-1"))
    with pytest.raises(ValueError, match=r"latin\.xml: not valid utf-8 text \(byte offset \d+\)") as info:
        load_synergy(path, table="x")
    assert "\n" not in str(info.value)
    with pytest.raises(RocFormatError, match="unknown text encoding 'klingon'"):
        read_roc_tables(_roc(decl='<?xml version="1.0" encoding="klingon"?>').encode())


def test_dimensions_larger_than_the_content_are_refused_before_allocating() -> None:
    with pytest.raises(EigenGraspFormatError, match=r"missing d2 .*dimensions=2000000000"):
        read_eigengrasps(_eigen("2000000000"))


@pytest.mark.parametrize("text", ["1_4", "١٤", "0x10", "1e", "--1", ""])
def test_numbers_are_plain_decimal_text(text: str) -> None:
    with pytest.raises(ValueError):
        parse_float(text)
    with pytest.raises(ValueError):
        parse_int(text)


def test_loose_numbers_in_files_are_refused() -> None:
    with pytest.raises(RocFormatError, match="'1_4' is not a number"):
        read_roc_tables(_roc(angle="1_4"))
    with pytest.raises(EigenGraspFormatError, match="is not a number"):
        read_eigengrasps(_eigen(attrs='d0="1_4" d1="0"'))
    with pytest.raises(EigenGraspFormatError, match="not an integer"):
        read_eigengrasps(_eigen(dims="1_0"))
    assert parse_float(" -1.5e-3\t") == -1.5e-3 and parse_int("+7") == 7


def test_an_alias_of_a_dimension_attribute_is_refused() -> None:
    with pytest.raises(EigenGraspFormatError, match="unexpected attribute 'd00'"):
        read_eigengrasps(_eigen(attrs='d0="1" d1="0" d00="7"'))


def test_a_file_is_parsed_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "roc.xml"
    path.write_text(_roc())
    calls = []
    real = ET.fromstring
    monkeypatch.setattr(xmlsource.ET, "fromstring", lambda data: calls.append(1) or real(data))
    load_synergy(path, table="Grasp")
    assert len(calls) == 1


def test_a_fitted_nonlinear_map_reads_back(tmp_path: Path) -> None:
    t = np.linspace(0, 1, 30)
    postures = np.column_stack([t, t**2, np.sin(t)])
    net = fit_nonlinear(postures, 1, seed=0, hidden=4, max_iter=30)
    path = tmp_path / "fit.npz"
    path.write_bytes(autoencoder_bytes(net, '{"version": "test"}'))
    g = load_synergy(path)
    z = net.control_box.lower + 0.3 * (net.control_box.upper - net.control_box.lower)
    assert np.allclose(g(z), net(z)) and g.n_joints == 3 and g.n_controls == 1
    assert np.allclose(g.jacobian(z), net.jacobian(z))
    np.savez(tmp_path / "other.npz", w1=np.zeros(2))
    with pytest.raises(AutoencoderFileError, match="format None"):
        read_autoencoder(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="do not apply"):
        load_synergy(path, table="x")
