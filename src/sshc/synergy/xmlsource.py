"""Reading the XML formats of synergy files: text, bytes, a path or a parsed element, to a checked root.

A file is read once, as bytes, and parsed once. Its encoding comes from a byte-order mark (UTF-8,
UTF-16, UTF-32) or the XML declaration (``<?xml version="1.0" encoding="ISO-8859-1"?>``), else it is
UTF-8; bytes that do not decode in that encoding, or an encoding Python does not know, give a
one-line error naming the file, the encoding and the offset.
"""

from __future__ import annotations

import codecs
import os
import re
import xml.etree.ElementTree as ET

__all__ = ["XmlSource", "detect_encoding", "parse_root", "read_xml"]

#: XML text (starting with ``<``), its bytes, a path to a file holding it, or an already parsed root.
XmlSource = str | bytes | os.PathLike[str] | ET.Element

_BOMS = (
    (codecs.BOM_UTF32_LE, "utf-32"),
    (codecs.BOM_UTF32_BE, "utf-32"),
    (codecs.BOM_UTF8, "utf-8-sig"),
    (codecs.BOM_UTF16_LE, "utf-16"),
    (codecs.BOM_UTF16_BE, "utf-16"),
)
#: Encodings the XML parser (expat) decodes itself, as ``codecs.lookup`` names them.
_EXPAT_CODECS = frozenset({"utf-8", "utf-8-sig", "utf-16", "latin-1", "ascii"})
_DECLARED = re.compile(rb"""^\s*<\?xml[^>]*?encoding\s*=\s*["']([A-Za-z0-9._-]+)["']""")


def detect_encoding(data: bytes) -> str:
    """The encoding of an XML document's bytes: its byte-order mark, else its declaration, else UTF-8."""
    for bom, name in _BOMS:
        if data.startswith(bom):
            return name
    match = _DECLARED.match(data[:256])
    return match.group(1).decode("ascii") if match else "utf-8"


def read_xml(source: XmlSource, what: str, error: type[ValueError] = ValueError) -> ET.Element:
    """Parse ``source`` once into its root element.

    Raises ``error`` with a one-line message starting with ``what`` for bytes that cannot be
    decoded or XML that is not well-formed; ``OSError`` for a file that cannot be read.
    """
    if isinstance(source, ET.Element):
        return source
    if isinstance(source, str) and source.lstrip("\ufeff \t\r\n").startswith("<"):
        data = source.lstrip("\ufeff").encode("utf-8")
        encoding = "utf-8"
        if _DECLARED.match(data[:256]):
            # The text is already decoded: its declaration no longer describes these bytes.
            data = re.sub(rb"""encoding\s*=\s*["'][A-Za-z0-9._-]+["']""", b'encoding="utf-8"', data, count=1)
    else:
        if isinstance(source, bytes):
            data = source
        else:
            with open(source, "rb") as fh:
                data = fh.read()
        encoding = detect_encoding(data)
        try:
            codec = codecs.lookup(encoding).name
        except LookupError:
            raise error(f"{what}: unknown text encoding {encoding!r} in the XML declaration") from None
        if codec not in _EXPAT_CODECS:
            data, encoding = _as_utf8(data, encoding, what, error), "utf-8"
    try:
        return ET.fromstring(data)
    except ET.ParseError as exc:
        _check_decodes(data, encoding, what, error)
        raise error(f"{what}: not well-formed XML ({exc})") from None


def _check_decodes(data: bytes, encoding: str, what: str, error: type[ValueError]) -> None:
    try:
        data.decode(encoding)
    except UnicodeDecodeError as exc:
        raise error(
            f"{what}: not valid {encoding} text (byte offset {exc.start}); save it as UTF-8 or name "
            "its encoding in the XML declaration"
        ) from None


def _as_utf8(data: bytes, encoding: str, what: str, error: type[ValueError]) -> bytes:
    """The document re-encoded as UTF-8 (for encodings the XML parser does not read itself)."""
    _check_decodes(data, encoding, what, error)
    text = data.decode(encoding).lstrip("\ufeff")
    declaration = r"""^(\s*<\?xml[^>]*?encoding\s*=\s*)["'][A-Za-z0-9._-]+["']"""
    text = re.sub(declaration, r'\1"utf-8"', text, count=1)
    return text.encode("utf-8")


def parse_root(source: XmlSource, root_tag: str, error: type[ValueError], what: str) -> ET.Element:
    """Parse ``source`` (see :func:`read_xml`) and return its root, which must be ``<root_tag>``.

    Raises ``error`` with a one-line message starting with ``what`` for a file that cannot be read or
    decoded, XML that is not well-formed, and a wrong root tag.
    """
    root = read_xml(source, what, error)
    if root.tag != root_tag:
        raise error(f"{what}: root element is <{root.tag}>, expected <{root_tag}>")
    return root
