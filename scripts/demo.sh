#!/usr/bin/env bash
# The main job on embedded defaults (local files, no servers): make a sample avatar, check it,
# animate it, and show what the tool refuses.
set -euo pipefail
out=${1:-demo-out}
arf=.venv/bin/arf
rm -rf "$out"
mkdir -p "$out"

echo "== arf sample: 65 joints, ~30k-vertex skinned body, 52 ARKit blendshapes, landmarks, textures, 2 LODs,"
echo "   and stored tracks (face: smile; body: wave, dance)"
$arf sample -o "$out/avatar.arf" --seed 7 --with-animation
echo "== arf validate --strict (container, document, every item, every LOD, every stored stream)"
$arf validate --strict "$out/avatar.arf"
echo "== arf inspect"
$arf inspect "$out/avatar.arf"
echo "== arf tracks list"
$arf tracks list "$out/avatar.arf"

echo "== arf stream encode: JSON samples -> AAU stream (an ARKit jawOpen + smile, 10 frames at 30 fps)"
python3 - "$out/smile.json" <<'PY'
import json, sys
units = [{"type": "CONFIG", "timestamp": 0, "profile": "urn:arfsec:framework:arkit:blendshapes:52", "timescale": 30.0}]
for f in range(1, 11):
    w = f / 10
    units.append({"type": "BLENDSHAPE", "timestamp": f, "set": 0, "entries": [
        {"index": 24, "weight": 0.6 * w}, {"index": 43, "weight": w}, {"index": 44, "weight": w}]})
json.dump(units, open(sys.argv[1], "w"), indent=1)
PY
$arf stream encode "$out/smile.json" -o "$out/smile.aau"
$arf stream validate "$out/smile.aau" --avatar "$out/avatar.arf"
$arf stream dump "$out/smile.aau" | head -8

echo "== arf animate: the encoded stream, then the stored wave, with PNG previews"
$arf animate "$out/avatar.arf" "$out/smile.aau" -o "$out/smile.npz" --preview "$out/preview-smile" --preview-frames 2
$arf animate "$out/avatar.arf" body --sequence wave -o "$out/wave.glb" --preview "$out/preview-wave" --preview-frames 3

echo "== arf policy check: the licence lets everyone perform, but not for commercial use"
echo '{"subject": "bob", "verified_age": 30, "intended_use": ["personal"]}' > "$out/bob.json"
echo '{"subject": "corp", "verified_age": 40, "intended_use": ["corporate"]}' > "$out/corp.json"
$arf policy check "$out/avatar.arf" --claims "$out/bob.json" --action animate --access public
if $arf policy check "$out/avatar.arf" --claims "$out/corp.json" --action animate --access public; then
  echo "unexpected: a corporate use was allowed"; exit 1
else
  echo "(refused, exit $?)"
fi

echo "== arf cat: one entry, read without touching the rest"
$arf cat "$out/avatar.arf" arf.json | head -c 200; echo " ..."
echo "== arf unpack, then pack again: the same bytes"
$arf unpack "$out/avatar.arf" -o "$out/unpacked"
$arf pack "$out/unpacked" -o "$out/repacked.arf"
cmp "$out/avatar.arf" "$out/repacked.arf" && echo "repacked package is byte-identical"
echo "== outputs in $out/:"
ls "$out" "$out"/preview-*
