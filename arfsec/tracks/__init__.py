"""Stored animation tracks in a package: list, add, extract, named sequences, and their checks.

ARF.md section 4 stores a track at `animations/<name>.aau`, declared as a data item of type
`application/mpeg.arf.aau`, and lists named sequences ("smile", "wave", "dance") in
`animations/index.json` as `{name, uri, start, end}` tick ranges. libarf writes its tracks at
fixed, undeclared paths (`animations/joints.bin`, `face.bin`, `landmarks.bin`; ARF.md section 9):
they are found by name and checked like declared ones, since a player will read them.

Reading is partial: `list_tracks` reads the central directory, `arf.json` and `index.json`;
`extract_track` reads `arf.json` and that one entry. `add_track` decodes the stream against the
package *before* writing, stores the caller's bytes unchanged (no re-encoding), and rewrites the
package atomically. Rewriting changes `arf.json`, so a signature over the old document no longer
verifies: the rewrite drops `META-INF/arfsec/` and says so.

```python
from arfsec.tracks import add_track, extract_track, list_tracks
result = add_track("avatar.arf", "smile", open("smile.aau", "rb").read(), sequences=[("smile", 0, 60)])
print(result.notes)                      # signature dropped, profile listed, ...
[t.name for t in list_tracks("avatar.arf").tracks]
assert extract_track("avatar.arf", "smile") == open("smile.aau", "rb").read()
```
"""

from __future__ import annotations

from arfsec.tracks._add import AddResult, add_track
from arfsec.tracks._checks import (
    StreamFindings,
    TrackCheck,
    check_stored_streams,
    check_stream,
    peek_profile,
    stream_constraints,
)
from arfsec.tracks._index import NamedSequence, check_index, parse_index, parse_sequence_spec, read_index
from arfsec.tracks._names import LIBARF_TRACKS, PROFILE_GROUPS, TRACK_DIR, check_track_name, track_uri
from arfsec.tracks._store import StoredStream, TrackInfo, TrackListing, extract_track, list_tracks, stored_streams

__all__ = [
    "LIBARF_TRACKS",
    "PROFILE_GROUPS",
    "TRACK_DIR",
    "AddResult",
    "NamedSequence",
    "StoredStream",
    "StreamFindings",
    "TrackCheck",
    "TrackInfo",
    "TrackListing",
    "add_track",
    "check_index",
    "check_stored_streams",
    "check_stream",
    "check_track_name",
    "extract_track",
    "list_tracks",
    "parse_index",
    "parse_sequence_spec",
    "peek_profile",
    "read_index",
    "stored_streams",
    "stream_constraints",
    "track_uri",
]
