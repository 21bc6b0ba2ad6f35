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
$arf stream dump "$out/smile.aau" | sed -n 1,8p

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
$arf cat "$out/avatar.arf" arf.json > "$out/arf.json"; head -c 200 "$out/arf.json"; echo " ..."
echo "== arf unpack, then pack again: the same bytes"
$arf unpack "$out/avatar.arf" -o "$out/unpacked"
$arf pack "$out/unpacked" -o "$out/repacked.arf"
if cmp -s "$out/avatar.arf" "$out/repacked.arf"; then echo "repacked package is byte-identical"; else
  echo "unexpected: the repacked package differs"; exit 1; fi
echo "== keys: an author signing key and a verifier encryption key (demo keystore in $out/home)"
export ARFSEC_HOME="$out/home"
export ARFSEC_PASSPHRASE="demo passphrase, not a secret"
$arf keys generate alice
$arf keys generate registry
$arf keys generate verifier --type x25519
$arf keys export alice > "$out/alice.pub.pem"
$arf keys export registry > "$out/registry.pub.pem"
$arf keys list

echo "== auth-features set: face and voice templates sealed (HPKE) to the verifier, then sign"
.venv/bin/python - "$out" <<'PY'
import sys
import numpy as np
out = sys.argv[1]
rng = np.random.default_rng(11)
face, voice = rng.normal(size=128).astype(np.float32), rng.normal(size=192).astype(np.float32)
np.save(f"{out}/face.npy", face)
np.save(f"{out}/voice.npy", voice)
np.save(f"{out}/live_face.npy", face + 0.2 * rng.normal(size=128).astype(np.float32))   # the owner, on camera
np.save(f"{out}/live_voice.npy", voice + 0.2 * rng.normal(size=192).astype(np.float32))
np.save(f"{out}/impostor_face.npy", rng.normal(size=128).astype(np.float32))             # someone else
PY
$arf auth-features set "$out/avatar.arf" --face "$out/face.npy" --voice "$out/voice.npy" --recipient verifier
$arf sign "$out/avatar.arf" --key alice --name alice/sample-avatar --version 1.0.0
echo "== a registry countersignature: the package is in signed form now, so only its tail is rewritten"
$arf sign "$out/avatar.arf" --key registry
$arf verify "$out/avatar.arf" --trust "$out/alice.pub.pem" --trust "$out/registry.pub.pem" --threshold 2
echo "== arf verify: trusted with the author's key (exit 0), valid but untrusted without it (exit 3)"
$arf verify "$out/avatar.arf" --trust "$out/alice.pub.pem"
set +e
$arf verify "$out/avatar.arf"; echo "(exit $?)"
set -e
echo "== auth-features check: the owner matches, an impostor does not"
$arf auth-features check "$out/avatar.arf" --face "$out/live_face.npy" --voice "$out/live_voice.npy" --key verifier \
  --trust "$out/alice.pub.pem"
set +e
$arf auth-features check "$out/avatar.arf" --face "$out/impostor_face.npy" --key verifier; echo "(exit $?)"
set -e
echo "== a tampered copy (one byte of the body mesh changed, zip CRCs fixed up) fails verification"
.venv/bin/python - "$out/avatar.arf" "$out/tampered.arf" <<'PY'
import sys
from arfsec.container import ZipReader, write_package
src, dst = sys.argv[1], sys.argv[2]
with ZipReader(src) as r:
    entries = {n: r.read(n) for n in r.names()}
mesh = bytearray(entries["meshes/body.glb"])
mesh[1000] ^= 0x01
entries["meshes/body.glb"] = bytes(mesh)
write_package(dst, entries, compress={n: False for n in entries})  # signed packages store every entry
PY
set +e
$arf verify "$out/tampered.arf" --trust "$out/alice.pub.pem"; rc=$?
set -e
if [ "$rc" -ne 4 ]; then echo "unexpected: the tampered copy gave exit $rc, not 4"; exit 1; fi
echo "(refused, exit $rc)"

echo "== protection: the full-detail LOD encrypted for one recipient (verifier); the low LOD stays readable"
$arf keys generate mallory --type x25519
$arf protect "$out/avatar.arf" --items lod:high_quality --group --recipient verifier -o "$out/protected.arf" | tail -4
$arf sign "$out/protected.arf" --key alice --name alice/sample-avatar --version 1.0.1
$arf verify "$out/protected.arf" --trust "$out/alice.pub.pem"
$arf validate "$out/protected.arf"
avatar_id=$($arf inspect --json "$out/protected.arf" | .venv/bin/python -c 'import json, sys; print(json.load(sys.stdin)["metadata"]["id"])')
echo "{\"subject\": \"vera\", \"verified_age\": 29, \"licenses\": [\"$avatar_id\"]}" > "$out/licensee.json"
echo '{"subject": "mallory", "verified_age": 35}' > "$out/mallory.json"
echo "== the licensee (holding the verifier key) animates the protected LOD"
$arf animate "$out/protected.arf" body --sequence wave --key verifier --claims "$out/licensee.json" --access public \
  -o "$out/wave-protected.npz" --preview "$out/preview-protected" --preview-frames 2
echo "== another user is refused by the policy before any key is used"
set +e
$arf animate "$out/protected.arf" body --sequence wave --key mallory --claims "$out/mallory.json" --access public \
  -o "$out/mallory.npz"; rc=$?
set -e
if [ "$rc" -ne 5 ]; then echo "unexpected: exit $rc, not 5"; exit 1; fi
echo "(refused, exit $rc)"
echo "== and, with no policy in the way, that user's key opens nothing (no licence for the kid)"
set +e
$arf animate "$out/protected.arf" body --key mallory -o "$out/mallory.npz"; rc=$?
set -e
if [ "$rc" -ne 5 ]; then echo "unexpected: exit $rc, not 5"; exit 1; fi
echo "(refused, exit $rc)"
echo "== the public low LOD still animates without any key"
$arf animate "$out/protected.arf" body --lod low_quality --sequence dance -o "$out/dance-low.npz"

echo "== registry: a TUF-signed registry on a free loopback port (SQLite and files under $out/registry)"
port=$(.venv/bin/python -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
url="http://127.0.0.1:$port"
$arf registry init --data "$out/registry" --json > "$out/registry-init.json"
root=$(.venv/bin/python -c 'import json, sys; print(json.load(open(sys.argv[1]))["root"])' "$out/registry-init.json")
$arf registry serve --data "$out/registry" --port "$port" --log-level warning > "$out/registry.log" 2>&1 &
registry_pid=$!
mirror_pid=""
stop_servers() {
  kill "$registry_pid" 2>/dev/null || true
  if [ -n "$mirror_pid" ]; then kill "$mirror_pid" 2>/dev/null || true; fi
  wait "$registry_pid" 2>/dev/null || true
  if [ -n "$mirror_pid" ]; then wait "$mirror_pid" 2>/dev/null || true; fi
}
trap stop_servers EXIT
.venv/bin/python - "$url" <<'PY'
import sys, time, httpx
for _ in range(300):
    try:
        if httpx.get(sys.argv[1] + "/api/v1/registry", timeout=1).status_code == 200:
            sys.exit(0)
    except httpx.HTTPError:
        time.sleep(0.1)
sys.exit("the registry did not start")
PY
echo "== arf login: the admin token on stdin, the TUF root from init (no trust on first use)"
.venv/bin/python -c 'import json, sys; print(json.load(open(sys.argv[1]))["adminToken"])' "$out/registry-init.json" \
  | $arf login "$url" --token-stdin --root "$root"
echo "== arf keys register: alice's signing key belongs to this account now"
$arf keys register alice
echo "== arf publish (resumable chunked upload; the registry verifies, countersigns and signs the TUF index)"
$arf publish "$out/avatar.arf"
echo "== arf search, arf info"
$arf search sample
$arf info alice/sample-avatar
echo "== the registry's web page for it: signers checked on the stored bytes, the licence in words, a 3D preview"
page="$url/alice/sample-avatar"
.venv/bin/python - "$page" <<'PY'
import re, sys, httpx
r = httpx.get(sys.argv[1], headers={"Accept": "text/html"}, timeout=120)
if r.status_code != 200 or "signature verified" not in r.text:
    sys.exit(f"unexpected: the package page answered {r.status_code} without 'signature verified'")
keyid = re.search(r'<tr class="signer publisher">.*?<code class="keyid">([0-9a-f]+)</code>', r.text, re.S).group(1)
lines = re.findall(r'<span class="sentence">([^<]+)</span>', r.text)
print(f"signature verified; signer key id {keyid}; licence: {' '.join(lines[:3])} ...")
PY
echo "package page: $page"
echo "== arf pull: TUF metadata, then length and sha256, then the signatures (publisher + registry)"
$arf pull alice/sample-avatar@1.0.0 -o "$out/pulled.arf"
$arf verify "$out/pulled.arf" --trust "$out/alice.pub.pem"
echo "== arf pull --lod low_quality: Range reads of that LOD's entries, the central directory, arf.json, envelope"
$arf pull alice/sample-avatar@1.0.0 --lod low_quality -o "$out/pulled-low.arf"
$arf verify "$out/pulled-low.arf" --trust "$out/alice.pub.pem"   # exit 0, reported as PARTIAL
if $arf verify "$out/pulled-low.arf" --trust "$out/alice.pub.pem" --complete > /dev/null; then
  echo "unexpected: a partial package passed --complete"; exit 1; fi
echo "== arf animate the pulled LOD (the body track, taken from the whole package), verified as it is read"
$arf tracks extract "$out/pulled.arf" body -o "$out/body.aau"
$arf animate "$out/pulled-low.arf" "$out/body.aau" --lod low_quality --trust "$out/alice.pub.pem" \
  -o "$out/body-pulled-low.npz" --preview "$out/preview-pulled-low" --preview-frames 2
echo "== a mirror that alters one byte of the package: the pull is refused, nothing is written"
mport=$(.venv/bin/python -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
.venv/bin/python - "$url" "$mport" > "$out/mirror.log" 2>&1 <<'PY' &
import sys, httpx
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
upstream, port = sys.argv[1], int(sys.argv[2])
class Mirror(BaseHTTPRequestHandler):
    def do_GET(self):
        r = httpx.get(upstream + self.path, headers={k: v for k, v in self.headers.items() if k.lower() != "host"})
        body = bytearray(r.content)
        if self.path.endswith("/download") and len(body) > 1000:
            body[len(body) // 2] ^= 1  # the tampering
        self.send_response(r.status_code)
        for k, v in r.headers.items():
            if k.lower() not in ("content-length", "transfer-encoding", "connection"):
                self.send_header(k, v)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(bytes(body))
ThreadingHTTPServer(("127.0.0.1", port), Mirror).serve_forever()
PY
mirror_pid=$!
sleep 1
.venv/bin/python -c 'import json, sys; print(json.load(open(sys.argv[1]))["adminToken"])' "$out/registry-init.json" \
  | $arf login "http://127.0.0.1:$mport" --token-stdin --root "$root" > /dev/null
set +e
$arf pull alice/sample-avatar@1.0.0 --registry "http://127.0.0.1:$mport" -o "$out/tampered-pull.arf"; rc=$?
set -e
if [ "$rc" -ne 4 ] || [ -e "$out/tampered-pull.arf" ]; then echo "unexpected: the tampered pull gave exit $rc"; exit 1; fi
echo "(refused, exit $rc)"

echo "== access control: the admin makes two accounts; each token is printed once"
export ARFSEC_REGISTRY="$url"   # the real registry again (the last login was the mirror's)
carol_home="$out/home-carol"; bob_home="$out/home-bob"
$arf user create carol --json > "$out/carol-user.json"
$arf user create bob --json > "$out/bob-user.json"
$arf user list
token_of() { .venv/bin/python -c 'import json, sys; print(json.load(open(sys.argv[1]))["token"])' "$1"; }
token_of "$out/carol-user.json" | ARFSEC_HOME="$carol_home" $arf login "$url" --token-stdin --root "$root"
token_of "$out/bob-user.json" | ARFSEC_HOME="$bob_home" $arf login "$url" --token-stdin --root "$root"
echo "== carol registers her own signing key and publishes a gated avatar under carol/ whose high LOD is"
echo "   protected, its content keys wrapped to the registry's key-release key, taken from its TUF-signed index (keyUri = the registry)"
ARFSEC_HOME="$carol_home" $arf keys generate carol
ARFSEC_HOME="$carol_home" $arf keys register carol
cp "$out/repacked.arf" "$out/gated.arf"
ARFSEC_HOME="$carol_home" $arf protect "$out/gated.arf" --items lod:high_quality --registry | tail -3
ARFSEC_HOME="$carol_home" $arf sign "$out/gated.arf" --key carol --name carol/gated-avatar --version 1.0.0
ARFSEC_HOME="$carol_home" $arf publish "$out/gated.arf" --visibility gated
echo "== bob may see it, but the registry's policy refuses the download (exit 5, the rule named)"
ARFSEC_HOME="$bob_home" $arf info carol/gated-avatar | sed -n 1,3p
set +e
ARFSEC_HOME="$bob_home" $arf pull carol/gated-avatar@1.0.0 -o "$out/bob-gated.arf"; rc=$?
set -e
if [ "$rc" -ne 5 ] || [ -e "$out/bob-gated.arf" ]; then echo "unexpected: exit $rc, not 5"; exit 1; fi
echo "(refused, exit $rc)"
echo "== bob asks for access; carol sees the request and approves it"
ARFSEC_HOME="$bob_home" $arf access request carol/gated-avatar --message "for my weekly stream"
ARFSEC_HOME="$carol_home" $arf access list carol/gated-avatar
ARFSEC_HOME="$carol_home" $arf access approve carol/gated-avatar bob
echo "== bob takes a download licence for 1.0.0, registers an X25519 key, and pulls: TUF, sha256, signatures,"
echo "   then the content keys he is entitled to, re-wrapped to his key, into bob-gated.arf.grant (encrypted)"
ARFSEC_HOME="$bob_home" $arf licence take carol/gated-avatar@1.0.0 --days 7 --json > "$out/bob-licence.json"
licence=$(.venv/bin/python -c 'import json, sys; print(json.load(open(sys.argv[1]))["id"])' "$out/bob-licence.json")
echo "licence $licence"
ARFSEC_HOME="$bob_home" $arf keys generate bob-device --type x25519
ARFSEC_HOME="$bob_home" $arf keys register bob-device
ARFSEC_HOME="$bob_home" $arf pull carol/gated-avatar@1.0.0 -o "$out/bob-gated.arf"
echo "== bob animates the protected high LOD with the grant"
ARFSEC_HOME="$bob_home" $arf animate "$out/bob-gated.arf" body --sequence wave --grant "$out/bob-gated.arf.grant" \
  -o "$out/bob-wave-high.npz"
echo "== carol revokes the licence; bob's next download and key request are refused at once"
ARFSEC_HOME="$carol_home" $arf licence list
ARFSEC_HOME="$carol_home" $arf licence revoke "$licence"
set +e
ARFSEC_HOME="$bob_home" $arf pull carol/gated-avatar@1.0.0 -o "$out/bob-gated-again.arf"; rc=$?
set -e
if [ "$rc" -ne 5 ] || [ -e "$out/bob-gated-again.arf" ]; then echo "unexpected: exit $rc, not 5"; exit 1; fi
echo "(refused, exit $rc)"
echo "== the audit log saw all of it, hash-chained"
$arf registry audit verify --data "$out/registry"

if [ "${DEMO_SERVE:-0}" = 1 ]; then
  kill "$mirror_pid" 2>/dev/null || true
  wait "$mirror_pid" 2>/dev/null || true
  mirror_pid=""
  echo "== DEMO_SERVE=1: serving the registry until interrupted (Ctrl-C); the demo avatar's page:"
  echo "   $page"
  wait "$registry_pid" || true
fi
stop_servers
trap - EXIT
echo "== registry stopped"

echo "== outputs in $out/:"
ls "$out" "$out"/preview-*
