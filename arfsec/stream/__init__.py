"""AAU animation streams (ARF.md section 7): typed units, codec, live and batch decoders.

The byte layout is libarf's, the only public one, isolated in `arfsec.stream.layout` until the
ISO/IEC 23090-39 text is published. This package takes plain parameters (`StreamConstraints`
describes an avatar's sets as numbers) and never imports `arfsec.model` or `arfsec.container`.

- `decode_stream` is the reference decoder: one object per unit, every check in order.
- `LiveParser` runs the same checks on bytes as they arrive, in bounded memory.
- `decode_track` decodes a stored track into `[frames, entries]` arrays, vectorised, with the
  same results and errors as `decode_stream`.
- `units_to_json` / `units_from_json` give the `vectors.json` form.

```python
>>> from arfsec.stream import ConfigUnit, JointUnit, encode_stream, decode_track
>>> import numpy as np
>>> eye = np.eye(4, dtype=np.float32).reshape(1, 16)
>>> data = encode_stream([ConfigUnit(0, "arf-body-v1", 30.0), JointUnit(0, 0, [3], eye)])
>>> decode_track(data).joint.runs[0].matrices.shape
(1, 1, 16)

```
"""

from arfsec.stream.batch import (
    JointRun,
    KindTrack,
    LandmarkRun,
    Run,
    Track,
    WeightRun,
    decode_track,
)
from arfsec.stream.codec import DecodeResult, decode_stream, decode_unit, encode_stream, encode_unit, unit_offsets
from arfsec.stream.jsonform import unit_from_json, unit_to_json, units_from_json, units_to_json
from arfsec.stream.live import LiveParser
from arfsec.stream.units import (
    BlendshapeUnit,
    ConfigUnit,
    JointUnit,
    LandmarkUnit,
    SampleUnit,
    StreamConstraints,
    StreamWarning,
    TextureUnit,
    Unit,
    UnknownUnit,
)

__all__ = [
    "BlendshapeUnit",
    "ConfigUnit",
    "DecodeResult",
    "JointRun",
    "JointUnit",
    "KindTrack",
    "LandmarkRun",
    "LandmarkUnit",
    "LiveParser",
    "Run",
    "SampleUnit",
    "StreamConstraints",
    "StreamWarning",
    "TextureUnit",
    "Track",
    "Unit",
    "UnknownUnit",
    "WeightRun",
    "decode_stream",
    "decode_track",
    "decode_unit",
    "encode_stream",
    "encode_unit",
    "unit_from_json",
    "unit_offsets",
    "unit_to_json",
    "units_from_json",
    "units_to_json",
]
