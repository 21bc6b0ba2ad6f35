#!/usr/bin/env bash
# The main job on embedded defaults: generate a sample avatar, validate it, inspect it.
set -euo pipefail
out=${1:-demo-out}
arf=.venv/bin/arf
mkdir -p "$out"
echo "== arf sample: a humanoid with 65 joints, 52 ARKit blendshapes, landmarks, textures, 2 LODs"
$arf sample -o "$out/avatar.arf" --seed 7
echo "== arf validate --strict"
$arf validate --strict "$out/avatar.arf"
echo "== arf inspect"
$arf inspect "$out/avatar.arf"
echo "== arf cat: one entry, read without touching the rest"
$arf cat "$out/avatar.arf" arf.json | head -c 300; echo " ..."
echo "== arf unpack, then pack again: the same bytes"
rm -rf "$out/unpacked"
$arf unpack "$out/avatar.arf" -o "$out/unpacked"
$arf pack "$out/unpacked" -o "$out/repacked.arf"
cmp "$out/avatar.arf" "$out/repacked.arf" && echo "repacked package is byte-identical"
