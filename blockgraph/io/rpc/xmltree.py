"""A small XML tree with source line numbers, for error messages that say where.

The standard ``ElementTree`` forgets line numbers; this builds the same tree through
``pyexpat`` and keeps each element's start line. Namespaces are stripped from tags (vendor
files use them inconsistently). Parse errors (truncated or malformed XML) raise
:class:`~blockgraph.errors.FileFormatError` with the expat line.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.parsers import expat

from blockgraph.errors import FileFormatError

__all__ = ["XmlNode", "parse_xml"]


@dataclass(eq=False)
class XmlNode:
    """One element: ``tag`` (namespace stripped), ``attrib``, stripped ``text``, ``line``, ``children``."""

    tag: str
    attrib: dict[str, str]
    line: int
    path: Path
    children: list[XmlNode] = field(default_factory=list)
    text: str = ""
    parent: XmlNode | None = field(default=None, repr=False)

    @property
    def xpath(self) -> str:
        """``Root/…/tag`` path of this element, for messages."""
        parts: list[str] = []
        node: XmlNode | None = self
        while node is not None:
            parts.append(node.tag)
            node = node.parent
        return "/".join(reversed(parts))

    def all(self, tag: str) -> list[XmlNode]:
        return [c for c in self.children if c.tag == tag]

    def find(self, tag_path: str) -> XmlNode | None:
        """The unique node at ``a/b/c`` below this one, None if absent; duplicates raise."""
        node = self
        for tag in tag_path.split("/"):
            hits = node.all(tag)
            if not hits:
                return None
            if len(hits) > 1:
                raise FileFormatError(
                    f"duplicated element (first at line {hits[0].line}): expected one <{tag}> in <{node.tag}>",
                    path=self.path, line=hits[1].line, field=hits[1].xpath,
                )  # fmt: skip
            node = hits[0]
        return node

    def require(self, tag_path: str, what: str = "") -> XmlNode:
        """Like :meth:`find` but a missing element raises, naming the full element path."""
        node = self.find(tag_path)
        if node is None:
            extra = f" ({what})" if what else ""
            raise FileFormatError(
                f"missing element <{tag_path.rsplit('/', 1)[-1]}> in <{self.tag}> (line {self.line}){extra}",
                path=self.path, field=f"{self.xpath}/{tag_path}",
            )  # fmt: skip
        return node

    def iter(self, tag: str) -> list[XmlNode]:
        """All descendants (depth first) with this tag."""
        out = []
        stack = list(reversed(self.children))
        while stack:
            n = stack.pop()
            if n.tag == tag:
                out.append(n)
            stack.extend(reversed(n.children))
        return out


def parse_xml(data: bytes, path: Path) -> XmlNode:
    """Parse ``data`` into :class:`XmlNode` s; malformed or truncated XML raises with the line."""
    parser = expat.ParserCreate()
    stack: list[XmlNode] = []
    texts: list[list[str]] = []
    root: list[XmlNode] = []

    def start(name: str, attrs: dict[str, str]) -> None:
        node = XmlNode(
            name.rsplit(":", 1)[-1],
            dict(attrs),
            parser.CurrentLineNumber,
            path,
            parent=stack[-1] if stack else None,
        )
        if stack:
            stack[-1].children.append(node)
        else:
            root.append(node)
        stack.append(node)
        texts.append([])

    def end(name: str) -> None:
        node = stack.pop()
        node.text = "".join(texts.pop()).strip()

    def chars(data: str) -> None:
        if texts:
            texts[-1].append(data)

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = chars
    parser.buffer_text = True
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        raise FileFormatError(
            f"malformed XML: {expat.errors.messages[exc.code]} (column {exc.offset})",
            path=path,
            line=exc.lineno,
        ) from None
    if not root:
        raise FileFormatError("no XML root element", path=path)
    return root[0]
