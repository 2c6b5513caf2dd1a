"""The report's HTF (triangles) and HPF (polygons) scene files.

Grammar (Jacob 1993, appendix 7.1; our reading is in ``docs/formats.md``)::

    <npoints> <npolygons>
    x y z                      npoints lines: vertex coordinates
    r g b                      npoints lines: vertex radiosities
    [<nfaces>]                 optional face-count line
    <polygons in face> <material index>      face header
    i j k [...]                one line per polygon: vertex indices

Faces follow each other until ``npolygons`` polygons have been read. Reading
accepts any ASCII whitespace, blank lines, CRLF line ends and ``#`` comments
(to the end of the line) and raises :class:`HTFError` naming the line of the
first problem; writing produces the canonical form, and
``loads(dumps(soup))`` reproduces every float64 bit.

This package's front is the public face; the parts live in :mod:`.soup`
(the data), :mod:`.read` and :mod:`.check` (reading), :mod:`.write` and
:mod:`.float_format` (writing; only the writer uses it, so it lives here).
The report's ``.fac`` files are a format of their own (one view per face,
:mod:`..fac`, written by :mod:`..views`' command): beside this package, not
in it.
"""

from .check import source_lines
from .read import load, loads
from .soup import HTFError, PolygonSoup
from .write import dump, dumps

__all__ = ["HTFError", "PolygonSoup", "loads", "load", "dumps", "dump", "source_lines"]
