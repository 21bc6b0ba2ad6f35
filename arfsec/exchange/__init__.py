"""Exchange with glTF 2.0 / GLB / VRM: the formats avatars arrive in and other tools read.

```python
from arfsec.exchange import ImportOptions, export_file, import_file
result = import_file("model.vrm", "avatar.arf", options=ImportOptions(age=30))
result.document.metadata.license      # VRM permissions, VRM 1.0 vocabulary
export_file("avatar.arf", "model.glb")  # skin, morph targets, tracks as animations
```

`arf import` / `arf export` are the command line. docs/exchange.md describes every
conversion decision; `arfsec.exchange.animation` converts glTF animations to AAU tracks and
back, `arfsec.exchange.vrm` reads VRM meta, humanoid and expressions, `arfsec.exchange.vrm_keep`
keeps the VRM extensions arfsec does not model and writes them back, `arfsec.exchange.vrma`
retargets a VRM Animation (.vrma) onto an avatar as a track (`arf tracks import`), and
`arfsec.exchange.scene` places an avatar in a glTF scene (`MPEG_node_avatar`, `arf scene`).
"""

from arfsec.exchange.animation import (
    BLENDSHAPE_URN,
    BODY_URN,
    Track,
    gltf_animations_to_tracks,
    track_to_animation,
)
from arfsec.exchange.gltf_export import ExportResult, export_file, export_gltf
from arfsec.exchange.gltf_import import ImportOptions, ImportResult, import_file, import_gltf
from arfsec.exchange.scene import ARF_AVATAR_TYPE, SceneAvatar, SceneExport, export_scene, load_scene
from arfsec.exchange.vrm import VRM_EXPRESSIONS_URN, VrmInfo, read_vrm
from arfsec.exchange.vrma import VrmaResult, import_vrma, vrma_stream

__all__ = [
    "ARF_AVATAR_TYPE",
    "BLENDSHAPE_URN",
    "BODY_URN",
    "VRM_EXPRESSIONS_URN",
    "ExportResult",
    "ImportOptions",
    "ImportResult",
    "SceneAvatar",
    "SceneExport",
    "Track",
    "VrmInfo",
    "VrmaResult",
    "export_file",
    "export_gltf",
    "export_scene",
    "gltf_animations_to_tracks",
    "import_file",
    "import_gltf",
    "import_vrma",
    "load_scene",
    "read_vrm",
    "track_to_animation",
    "vrma_stream",
]
