"""Which container a package is, by its first bytes (format decision I7), and a reader for it.

The magic decides, never the file name: `PK\\x03\\x04` (or an empty zip's `PK\\x05\\x06`) is the
zip form, `ftyp` at offset 4 the ISOBMFF form. Anything else goes to the zip reader, whose
errors already explain a file that is neither.
"""

from __future__ import annotations

from arfsec.container.isobmff.magic import Source, is_isobmff_source
from arfsec.container.isobmff.reader import IsobmffReader
from arfsec.container.reader import ZipReader
from arfsec.limits import DEFAULT_LIMITS, Limits

__all__ = ["ContainerReader", "Source", "is_isobmff_source", "open_container"]

#: What `Package.reader` is: both answer names/info/read/read_range/open/entries/close.
ContainerReader = ZipReader | IsobmffReader


def open_container(source: Source, *, limits: Limits = DEFAULT_LIMITS) -> ContainerReader:
    """The validated reader for `source`'s container (see the module docstring)."""
    if is_isobmff_source(source):
        return IsobmffReader(source, limits=limits)
    return ZipReader(source, limits=limits)
