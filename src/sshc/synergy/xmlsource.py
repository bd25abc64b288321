"""Reading the XML formats of synergy files: text, bytes or a path, to a checked root element."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

__all__ = ["XmlSource", "parse_root"]

#: XML text (starting with ``<``), its bytes, or a path to a file holding it.
XmlSource = str | bytes | os.PathLike[str]


def parse_root(source: XmlSource, root_tag: str, error: type[ValueError], what: str) -> ET.Element:
    """Parse ``source`` and return its root, which must be ``<root_tag>``.

    Raises ``error`` with a one-line message starting with ``what`` for XML that is not
    well-formed and for a wrong root tag.
    """
    if isinstance(source, bytes):
        text = source.decode("utf-8")
    elif isinstance(source, str) and source.lstrip().startswith("<"):
        text = source
    else:
        with open(source, encoding="utf-8") as fh:
            text = fh.read()
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise error(f"{what}: not well-formed XML ({exc})") from None
    if root.tag != root_tag:
        raise error(f"{what}: root element is <{root.tag}>, expected <{root_tag}>")
    return root
