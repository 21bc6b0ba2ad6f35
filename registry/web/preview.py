"""Previews of one LOD: a GLB for the browser's three.js viewer, PNG renders as the fallback.

Both are made from the stored package with arfsec's public API (`arfsec.exchange.export_gltf`:
geometry, skin, morph targets and the stored tracks as glTF animations; `arfsec.preview`
renders for the PNGs) and cached on disk under `DATA/web-cache/`, named by the blob's sha256
and the LOD's position, so every server process sharing `DATA` makes each at most once (a
blob never changes). Written atomically (temp file, rename).

Checks, in order:
1. the version exists and its blob is sound (`Registry.blob_for`, the API's path);
2. the asset and LOD exist in the stored document;
3. the LOD holds no protected item: protected LODs are never previewed, to a licence holder
   either (the server would have to open the content keys it only ever releases wrapped);
4. the cached file, else the export, bounded by the registry's `Limits`.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from pathlib import Path

from registry.errors import RegistryError
from registry.service import Principal, Registry
from registry.web.stored import LodView, open_stored, stored_view

__all__ = ["PNG_VIEWS", "glb", "png", "previewable"]

PNG_VIEWS = ("front", "side")
_locks: dict[str, threading.Lock] = {}
_locks_guard = threading.Lock()


def previewable(lod: LodView) -> bool:
    """Whether a viewer may see this LOD rendered (protected items: never, step 3)."""
    return not lod.protected


def _lod(registry: Registry, owner: str, name: str, version: str, index: int,
         who: Principal | None) -> tuple[str, LodView]:
    """The blob and LOD number `index` (the order of the document's assets and their LODs)."""
    sha, _size = registry.blob_for(owner, name, version, who, route="preview", action="read-metadata")
    view = stored_view(registry, owner, name, version, who)
    if not 0 <= index < len(view.lods):
        raise RegistryError("NAME_UNKNOWN", "the package has no such LOD", lod=index)
    row = view.lods[index]
    if not previewable(row):
        raise RegistryError("DENIED", f"LOD {row.asset}/{row.lod} holds protected items; it is not previewed",
                            lod=index)
    return sha, row


def _cached(registry: Registry, filename: str, make: Callable[[], bytes]) -> bytes:
    directory = registry.settings.data_dir / "web-cache"
    path = directory / filename
    if path.exists():
        return path.read_bytes()
    with _locks_guard:
        lock = _locks.setdefault(filename, threading.Lock())
    with lock:
        if path.exists():
            return path.read_bytes()
        data: bytes = make()
        directory.mkdir(parents=True, exist_ok=True)
        tmp = directory / f".{filename}.{os.getpid()}.{threading.get_ident()}.tmp"
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        Path(tmp).replace(path)
        return data


def glb(registry: Registry, owner: str, name: str, version: str, index: int, who: Principal | None) -> bytes:
    """The LOD as a GLB with the stored tracks as animations."""
    from arfsec.exchange import export_gltf

    sha, row = _lod(registry, owner, name, version, index, who)

    def make() -> bytes:
        f, pkg = open_stored(registry, sha)
        try:
            return export_gltf(pkg, asset=row.asset, lod=row.lod, limits=registry.limits).glb
        finally:
            pkg.close()
            f.close()

    return _cached(registry, f"{sha}-{index}.glb", make)


def png(registry: Registry, owner: str, name: str, version: str, index: int, view: str,
        who: Principal | None) -> bytes:
    """A shaded render of the LOD at rest, from the front or the side (`arfsec.preview`)."""
    if view not in PNG_VIEWS:
        raise RegistryError("NAME_UNKNOWN", "no such view", view=view[:20])
    import numpy as np

    from arfsec import Avatar, render_png

    sha, row = _lod(registry, owner, name, version, index, who)

    def make() -> bytes:
        f, pkg = open_stored(registry, sha)
        try:
            avatar = Avatar.load(pkg, asset=row.asset, lod=row.lod, limits=registry.limits)
        finally:
            pkg.close()
            f.close()
        positions, faces, offset = [], [], 0
        for m in avatar.meshes:
            positions.append(m.positions)
            faces.append(m.faces.astype(np.int64) + offset)
            offset += m.positions.shape[0]
        if not positions:
            raise RegistryError("NAME_UNKNOWN", "the LOD has no mesh to render", asset=row.asset, lod=row.lod)
        return render_png(np.concatenate(positions), np.concatenate(faces), size=384, view=view)

    return _cached(registry, f"{sha}-{index}-{view}.png", make)
