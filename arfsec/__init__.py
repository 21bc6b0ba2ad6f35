"""arfsec: a security- and DRM-aware package manager for MPEG ARF avatars (ISO/IEC 23090-39).

```python
import arfsec
report = arfsec.validate_package("avatar.arf", mode="strict")
avatar = arfsec.Avatar.load("avatar.arf", lod="high_quality")
```

Public names are loaded on first use (PEP 562), so `import arfsec` and `arf --help`
stay fast: numpy and the codecs are imported only by what needs them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from arfsec._internal.lazy import lazy_exports

__version__ = "0.1.0"

# public name -> module that defines it
_EXPORTS: dict[str, str] = {
    "ArfError": "arfsec.errors",
    "DocumentInvalid": "arfsec.errors",
    "LimitExceeded": "arfsec.errors",
    "MalformedError": "arfsec.errors",
    "Problem": "arfsec.errors",
    "UsageError": "arfsec.errors",
    "DEFAULT_LIMITS": "arfsec.limits",
    "Limits": "arfsec.limits",
    "Document": "arfsec.model",
    "DocumentIndex": "arfsec.model",
    "parse_document": "arfsec.model",
    "serialize_document": "arfsec.model",
    "Package": "arfsec.package",
    "build_package": "arfsec.package",
    "pack_directory": "arfsec.package",
    "Avatar": "arfsec.avatar",
    "ValidationReport": "arfsec.validate",
    "validate_package": "arfsec.validate",
    "SampleOptions": "arfsec.sample.build",
    "generate_sample": "arfsec.sample.build",
    "VerifiedPackage": "arfsec.security.verified",
    "open_verified": "arfsec.security.verified",
    "PartialResult": "arfsec.security.partial",
    "extract_partial": "arfsec.security.partial",
    "LibarfExport": "arfsec.exchange.libarf",
    "export_libarf": "arfsec.exchange.libarf",
    "SceneAvatar": "arfsec.exchange.scene",
    "SceneExport": "arfsec.exchange.scene",
    "export_scene": "arfsec.exchange.scene",
    "load_scene": "arfsec.exchange.scene",
    "open_frame_writer": "arfsec.framesink",
    "ConvertResult": "arfsec.container.isobmff.convert",
    "container_kind": "arfsec.container.isobmff.convert",
    "convert_package": "arfsec.container.isobmff.convert",
    "IsobmffReader": "arfsec.container.isobmff.reader",
    "RecordResult": "arfsec.container.isobmff.recorder",
    "TrackRecorder": "arfsec.container.isobmff.recorder",
    "write_isobmff": "arfsec.container.isobmff.writer",
    "AnimateRequest": "arfsec.playback",
    "PolicyCheck": "arfsec.playback",
    "run_animation": "arfsec.playback",
    "choose_skinning_backend": "arfsec.animate.skin:choose_backend",
    "atomic_write": "arfsec._internal.atomic",
    "parse_strict_json": "arfsec._internal.strictjson:loads",
    "render_png": "arfsec.preview",
    "document_schema": "arfsec.docschema",
}

__all__ = [
    "DEFAULT_LIMITS",
    "AnimateRequest",
    "ArfError",
    "Avatar",
    "ConvertResult",
    "Document",
    "DocumentIndex",
    "DocumentInvalid",
    "IsobmffReader",
    "LibarfExport",
    "LimitExceeded",
    "Limits",
    "MalformedError",
    "Package",
    "PartialResult",
    "PolicyCheck",
    "Problem",
    "RecordResult",
    "SampleOptions",
    "SceneAvatar",
    "SceneExport",
    "TrackRecorder",
    "UsageError",
    "ValidationReport",
    "VerifiedPackage",
    "__version__",
    "atomic_write",
    "build_package",
    "choose_skinning_backend",
    "container_kind",
    "convert_package",
    "document_schema",
    "export_libarf",
    "export_scene",
    "extract_partial",
    "generate_sample",
    "load_scene",
    "open_frame_writer",
    "open_verified",
    "pack_directory",
    "parse_document",
    "parse_strict_json",
    "render_png",
    "run_animation",
    "serialize_document",
    "validate_package",
    "write_isobmff",
]


__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)


if TYPE_CHECKING:
    from arfsec._internal.atomic import atomic_write
    from arfsec._internal.strictjson import loads as parse_strict_json
    from arfsec.animate.skin import choose_backend as choose_skinning_backend
    from arfsec.avatar import Avatar
    from arfsec.container.isobmff.convert import ConvertResult, container_kind, convert_package
    from arfsec.container.isobmff.reader import IsobmffReader
    from arfsec.container.isobmff.recorder import RecordResult, TrackRecorder
    from arfsec.container.isobmff.writer import write_isobmff
    from arfsec.docschema import document_schema
    from arfsec.errors import ArfError, DocumentInvalid, LimitExceeded, MalformedError, Problem, UsageError
    from arfsec.exchange.libarf import LibarfExport, export_libarf
    from arfsec.exchange.scene import SceneAvatar, SceneExport, export_scene, load_scene
    from arfsec.framesink import open_frame_writer
    from arfsec.limits import DEFAULT_LIMITS, Limits
    from arfsec.model import Document, DocumentIndex, parse_document, serialize_document
    from arfsec.package import Package, build_package, pack_directory
    from arfsec.playback import AnimateRequest, PolicyCheck, run_animation
    from arfsec.preview import render_png
    from arfsec.sample.build import SampleOptions, generate_sample
    from arfsec.security.partial import PartialResult, extract_partial
    from arfsec.security.verified import VerifiedPackage, open_verified
    from arfsec.validate import ValidationReport, validate_package
