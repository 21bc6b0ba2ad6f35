"""Every bound arfsec enforces on outside input, in one place.

Limits are checked while streaming and before allocating, so a hostile package fails fast
and in bounded memory. Defaults are generous for real avatars (a 100k-vertex body with a
few hundred blendshapes and 4k textures is well inside them) and tight for bombs.
Raise a limit only for input you trust: `Limits(max_entry_size=8 * GiB)`.
"""

from __future__ import annotations

from typing import Any, ClassVar, dataclass_transform

__all__ = ["DEFAULT_LIMITS", "GiB", "KiB", "Limits", "MiB"]

KiB = 1024
MiB = 1024 * KiB
GiB = 1024 * MiB


@dataclass_transform(kw_only_default=True, frozen_default=True)
class _FrozenRecord:
    """A frozen, keyword-only record whose defaults are its class attributes.

    Type checkers read a subclass as a frozen dataclass (PEP 681). At run time it is not one,
    because `dataclasses` compiles `__init__`, `__eq__`, `__repr__` and `__hash__` over all of
    `Limits`' fields when the class is made: ~8 ms of this module's import, which every `arf`
    command pays (issue 15). An instance holds only the limits it was given; the others are
    the class's.
    """

    _names: ClassVar[tuple[str, ...]] = ()
    _defaults: ClassVar[dict[str, Any]] = {}

    def __init_subclass__(cls) -> None:
        cls._names = tuple(cls.__annotations__)
        cls._defaults = {name: getattr(cls, name) for name in cls._names}

    def __init__(self, **changes: Any) -> None:
        unknown = changes.keys() - self._defaults.keys()
        if unknown:
            raise TypeError(f"unknown limit(s): {', '.join(sorted(unknown))}")
        self.__dict__.update(changes)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"{type(self).__name__} is frozen: use .with_({name}=...) for a changed copy")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"{type(self).__name__} is frozen")

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(getattr(self, n) == getattr(other, n) for n in self._names)

    def __hash__(self) -> int:
        return hash(tuple(getattr(self, n) for n in self._names))

    def __repr__(self) -> str:
        """Only the limits that differ from the defaults: the ones a reader wants to see."""
        changed = [f"{n}={getattr(self, n)!r}" for n in self._names if getattr(self, n) != self._defaults[n]]
        return f"{type(self).__name__}({', '.join(changed)})"


class Limits(_FrozenRecord):
    # Zip container. 65,535 is the classic zip entry limit; allowing ZIP64 counts beyond it
    # but capping at 100k keeps a central-directory parse under ~0.3 s and ~50 MB.
    max_entries: int = 100_000
    # Size of the central directory we are willing to read into memory.
    max_central_directory: int = 64 * MiB
    # One entry's uncompressed size. The largest real item is a dense weight tensor
    # (100k vertices x 100 joints x 4 bytes = 40 MB); 4 GiB leaves room for video textures.
    max_entry_size: int = 4 * GiB
    # Sum of all uncompressed sizes in one package.
    max_total_size: int = 16 * GiB
    # DEFLATE ratio cap. Real meshes and JSON compress 2-20x; bombs reach 1000x.
    max_compression_ratio: float = 200.0
    # The ratio cap applies only above this size: tiny JSON entries can compress far better.
    ratio_exempt_below: int = 1 * MiB
    # Entry names: bytes of UTF-8 and path components.
    max_name_length: int = 1024
    max_path_depth: int = 32

    # JSON documents (arf.json, manifests, policies).
    # arf.json of a 100k-node scene is about 20 MB; manifests and policies are far smaller.
    max_json_size: int = 32 * MiB
    max_json_depth: int = 64

    # Binary items.
    max_tensor_dims: int = 8
    max_tensor_elements: int = 1 << 30  # 4 GiB of float32
    max_glb_size: int = 2 * GiB
    max_gltf_accessor_count: int = 1 << 26  # 67M elements per accessor
    max_gltf_nodes: int = 100_000
    # Decoded bytes of one glTF accessor. An accessor without a bufferView (zero-filled, or
    # sparse over zeros) is backed by no input bytes, so without this a few bytes of JSON
    # could ask for count x MAT4 = 4 GiB. 1 GiB is ~90M float32 VEC3 vertices.
    max_gltf_accessor_bytes: int = 1 * GiB

    # Document model: per-collection item counts (a 100k-node scene is far beyond any avatar).
    max_collection_items: int = 100_000

    # AAU animation streams (arfsec.stream). Declared payload length of one unit: the layout's
    # largest sample (JOINT with velocities, 65,536 entries) is 9 + 65,536 x 130 B = 8.1 MiB, a
    # real one (100 joints) 13 KB. 1 MiB still fits 8,000 joints with velocities and every
    # blendshape sample the layout allows; it bounds what the live parser buffers per unit.
    max_aau_payload: int = 1 * MiB
    # Units in one stream decoded at once: 2 h of a 90 Hz face + body + landmark capture. The
    # per-unit decoder spends ~0.5 KB of Python objects per unit, so this keeps it near 1 GB.
    max_aau_units: int = 2_000_000

    # Signatures (arfsec.security; ARF.md section 6). A manifest line is about 130 bytes plus
    # the path, so 100k entries (max_entries) need about 16 MB; the envelope adds base64 (4/3)
    # and the signatures. Both are read into memory, so they are capped before reading.
    max_manifest_size: int = 24 * MiB
    max_envelope_size: int = 33 * MiB
    # Author plus countersignatures (registry, mirrors). python-tuf counts thresholds over a
    # handful of keys; 16 leaves room for rotation overlaps and bounds verification to ~2 ms.
    max_signatures: int = 16
    # Public keys fetched or read by URI: a JWK or PEM of one key is < 1 KiB. 64 KiB refuses
    # "endless data" (TUF) long before it costs anything.
    max_key_size: int = 64 * KiB
    # https: key fetch: connect and per-read timeouts, plus an overall deadline that stops a
    # server dripping one byte per read timeout (SECURITY.md 10 F6, "slow retrieval").
    key_fetch_timeout: float = 10.0
    key_fetch_deadline: float = 30.0
    # authenticationFeatures: elements of one feature vector. Face embeddings are 128-2048
    # float32 values, speaker embeddings 192-512; 65,536 is generous and caps a decrypt at 256 KiB.
    max_feature_elements: int = 65_536

    # arf animate (arfsec.framesink). Deformed frames held in memory at once: frames stream to
    # the output as they are made, in writes of about 4 MiB, never more than this; one frame
    # larger than this is refused. Issue 10: a 200 KB stream once made animate hold 10,000
    # frames (1.4 GiB). 64 MiB is one frame of 5.5M vertices, or 55 frames of a 100k-vertex body.
    max_animate_held_bytes: int = 64 * MiB

    # Operation budgets (issue 10): totals per decode, not per item. A glTF asset's decoded
    # bytes, summed over every accessor it is asked to decode (each primitive's attributes,
    # indices and morph targets, each decode of a shared accessor again), refused before the
    # first allocation. The absolute cap is the largest GLB we read (max_glb_size); the ratio
    # is decoded bytes per byte of GLB: real meshes decode at 1-4x (normalized uint8 to float32
    # is 4x), sparse morph targets on a body mesh at ~15x, while a 264-byte GLB of zero-filled
    # accessors asked for 1.6 GiB (6 million x). Small assets are exempt from the ratio.
    max_gltf_decoded_bytes: int = 2 * GiB
    max_gltf_expansion: float = 64.0
    # One Avatar.load: bytes of the items it reads plus what it decodes from them (glTF arrays,
    # dense skin weights). Absolute cap: a 100k-vertex avatar with a few hundred blendshapes
    # loads ~1.5 GB. Ratio: per byte of the package file, as for the glTF ratio (zip entries are
    # capped at max_compression_ratio, decoding adds its own expansion on top).
    max_load_bytes: int = 8 * GiB
    max_load_expansion: float = 256.0
    # Below this many decoded bytes neither ratio applies (a 100 KB package may load 64 MiB).
    expansion_exempt_below: int = 64 * MiB
    # Warnings kept per stream or validation; the rest are counted (4 million warnings from a
    # 71 KB track cost 1.6 GiB). A human reads the first few hundred at most.
    max_warnings_kept: int = 1000
    # Units of an unknown type in one stream, each skipped one at a time in Python (~10 us and
    # an object): 65,536 covers an extension sample at 90 Hz for 12 minutes interleaved with
    # known ones; 2 million header-only units (10 MB, 71 KB deflated) took 25 s.
    max_aau_skipped_units: int = 65_536

    # Registry server (registry/; SECURITY.md 8). PyPI refuses files over 100 MB and projects
    # over 10 GB by default; avatar packages with 4k textures run larger and the issue's
    # benchmark publishes 1 GiB, so 2 GiB per package and 20 GiB per owner.
    registry_max_package_bytes: int = 2 * GiB
    registry_max_owner_bytes: int = 20 * GiB
    # Upload chunks (OCI leaves the size to the registry): 8 MiB is what a client is told to
    # send; one PATCH body may carry at most 64 MiB, which bounds one request's disk write.
    registry_chunk_bytes: int = 8 * MiB
    registry_max_chunk_bytes: int = 64 * MiB
    # JSON request bodies (upload start, key registration, yank): a PEM key and a reason fit easily.
    registry_max_json_body: int = 64 * KiB
    # Search: query characters and results per answer (a page, as PyPI's JSON search).
    registry_max_query: int = 256
    registry_max_search_results: int = 100

    # Registry client (arfsec.client; issue 13). JSON answers of the registry API: a package
    # with 1,000 versions, each listing its LODs' entries, is about 2 MB; 8 MiB refuses endless
    # data (SECURITY.md 1.2) long before it costs anything.
    max_registry_json: int = 8 * MiB
    # Connect and per-read timeouts for the API and for TUF, plus a deadline per metadata file
    # and a minimum rate for target files, so a one-byte-per-second drip fails (10 F6).
    registry_timeout: float = 30.0
    tuf_fetch_timeout: float = 10.0
    tuf_fetch_deadline: float = 30.0
    registry_min_rate: int = 256 * KiB
    # 429 Retry-After (OCI TOOMANYREQUESTS, SECURITY.md 10 D8): honoured this many times, never
    # waiting more than the cap (a hostile server must not park the client for hours).
    registry_retries: int = 3
    registry_retry_after_max: float = 30.0
    # Upload chunks: the server proposes `chunkBytes`; the client holds one chunk in memory.
    # Resumes after a dropped connection (status GET) before giving up.
    registry_chunk_max: int = 64 * MiB
    registry_upload_resumes: int = 8
    # Redirects followed on a download (OCI allows a 307 to storage); more is a loop.
    registry_max_redirects: int = 3
    # TUF root versions walked in one refresh (python-tuf's default, SECURITY.md 1.5): a
    # registry rotating its root daily needs 256 only after most of a year offline.
    tuf_max_root_rotations: int = 256
    # One TUF root file (python-tuf's root_max_length, 512,000 bytes), also the initial root
    # given to `arf login --root`.
    tuf_max_root_bytes: int = 512_000
    # The sealed login record and the sealed token under ARFSEC_HOME: a few hundred bytes each;
    # a planted larger file is refused before it is parsed.
    registry_login_file: int = 16 * KiB
    registry_token_file: int = 64 * KiB
    # The registry's key-release public key as its signed index lists it (an X25519 PEM is
    # 113 bytes): a larger one is refused before it is hashed.
    registry_key_release_pem: int = 4 * KiB

    # ISOBMFF container (arfsec.container.isobmff; issue 17). Nesting: a real file nests
    # moov/trak/mdia/minf/stbl/stsd/entry/box = 8 deep, meta/iprp/ipco/prop = 4; 16 leaves
    # room for udta and sinf/schi chains and stops a depth bomb long before Python's stack.
    max_box_depth: int = 16
    # Boxes walked in one file: one infe per item (max_entries) plus a few hundred structural
    # boxes; 4x max_entries keeps the walk of a hostile file near a second.
    max_boxes: int = 400_000
    # The file-level meta box is read into memory whole (like the zip central directory): at
    # about 60 bytes of infe + 26 of iloc per item plus the idat document (max_json_size),
    # 100k items need about 41 MB; 64 MiB is max_central_directory's number.
    max_meta_size: int = 64 * MiB
    # Extents of one item. arfsec writes one; HEIF writers split a large item in a few (grid
    # tiles are separate items). 64 bounds the iloc parse per item and the range mapping.
    max_item_extents: int = 64
    # Everyday use (CLI, keystore). A passphrase file holds one line; 4 KiB is far above any
    # passphrase and below a file given by mistake (a key, a package): refused, not truncated.
    max_passphrase_file: int = 4 * KiB
    # Key and grant files read from disk (they may be planted): one key record is < 1 KiB;
    # a grant of max_grant_keys content keys is ~100 bytes a key.
    max_key_file: int = 16 * KiB
    max_grant_file: int = 1 * MiB
    max_grant_keys: int = 10_000
    # scrypt parameters a key or grant file may ask for: N=2**18, r=16 is 512 MiB of memory,
    # p=4 four times the work; a planted file asking more is refused before deriving.
    max_scrypt_n: int = 2**18
    max_scrypt_r: int = 16
    max_scrypt_p: int = 4
    # A face/voice feature vector file (.npy): max_feature_elements float32 values and a header.
    max_feature_file: int = 4 * MiB
    # PNG textures: 8192 x 8192 pixels is the largest texture GPUs commonly take (GL_MAX_TEXTURE_SIZE).
    max_png_pixels: int = 8192 * 8192
    # One HTTP Range read of a remote package (client/range_file.py): the largest entry read at once.
    max_http_read: int = 64 * MiB
    # A did:key of a 32-byte key is 56 characters; 128 bounds the base58 work on hostile input.
    max_did_length: int = 128
    # A decoded signature: Ed25519 and P-256 r||s are 64 bytes; 512 bounds hostile base64 work.
    max_signature_bytes: int = 512
    # Names and ids: a sequence name, a manifest's package id.
    max_sequence_name: int = 256
    max_manifest_id: int = 256
    # Members of a content-rating list read by the policy (policy/ratings.py); a longer list
    # reads as unreadable. Rating vocabularies have a few dozen descriptors.
    max_rating_list: int = 64

    def with_(self, **changes: int | float) -> Limits:
        """A copy with some limits changed; named so call sites read as intent."""
        return Limits(**{**self.__dict__, **changes})


DEFAULT_LIMITS = Limits()
