// The 3D preview: the server's GLB export of one LOD in three.js (served by this app from the
// copy `make tools` installs), orbit controls, and a play button per stored sequence. The
// sequence's glTF animation is the whole track; a sequence plays its [start, end] seconds once.
// State for tests and people alike: #viewer[data-state] is loading | ready | playing | done |
// failed, #viewer[data-ready-ms] the time from navigation start to the first frame drawn, and
// #viewer[data-time] the playing sequence's position (seconds).
import * as THREE from "/-/three/build/three.module.js";
import { GLTFLoader } from "/-/three/examples/jsm/loaders/GLTFLoader.js";
import { OrbitControls } from "/-/three/examples/jsm/controls/OrbitControls.js";

performance.mark("arf-viewer-start");  // three.js is loaded and parsed
const box = document.getElementById("viewer");
const canvas = document.getElementById("viewer-canvas");
const status = document.getElementById("viewer-status");
const buttons = [...document.querySelectorAll("button.play")];

function fallback(reason) {
  box.dataset.state = "failed";
  status.textContent = `The 3D preview could not start (${reason}); this is a render the server made instead.`;
  const img = document.createElement("img");
  img.src = box.dataset.png;
  img.alt = "server-rendered preview";
  img.width = 384;
  img.height = 384;
  canvas.replaceWith(img);
}

function start() {
  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
  } catch (e) {
    fallback("this browser has no WebGL");
    return;
  }
  renderer.setPixelRatio(1);
  renderer.setSize(canvas.width, canvas.height, false);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xf3f4f7);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x667788, 2.2));
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(1, 2, 3);
  scene.add(sun);
  const camera = new THREE.PerspectiveCamera(35, canvas.width / canvas.height, 0.01, 1000);
  const controls = new OrbitControls(camera, canvas);
  controls.enableDamping = false;
  let mixer = null;
  let action = null;
  let end = 0;
  let last = performance.now();

  function draw() {
    renderer.render(scene, camera);
  }

  function frame() {
    const now = performance.now();
    const dt = (now - last) / 1000;
    last = now;
    if (mixer && action) {
      mixer.update(dt);
      box.dataset.time = action.time.toFixed(3);
      if (action.time >= end) {
        action.time = end;
        mixer.update(0);
        action.paused = true;
        action = null;
        box.dataset.state = "done";
        buttons.forEach((b) => { b.disabled = false; });
      }
    }
    controls.update();
    draw();
    requestAnimationFrame(frame);
  }

  new GLTFLoader().load(box.dataset.glb, (gltf) => {
    performance.mark("arf-glb-loaded");
    const model = gltf.scene;
    scene.add(model);
    const bounds = new THREE.Box3().setFromObject(model);
    const centre = bounds.getCenter(new THREE.Vector3());
    const size = bounds.getSize(new THREE.Vector3());
    const radius = Math.max(size.x, size.y, size.z) || 1;
    camera.position.set(centre.x, centre.y, centre.z + radius * 1.9);
    camera.near = radius / 100;
    camera.far = radius * 100;
    camera.updateProjectionMatrix();
    controls.target.copy(centre);
    controls.update();
    // a face-only sequence (morph weights, no joints) is shown on the head: the top of the model
    const head = new THREE.Vector3(centre.x, bounds.max.y - size.y * 0.07, centre.z);
    const faceView = () => {
      controls.target.copy(head);
      camera.position.set(head.x, head.y, head.z + size.y * 0.35);
      controls.update();
    };
    const bodyView = () => {
      controls.target.copy(centre);
      camera.position.set(centre.x, centre.y, centre.z + radius * 1.9);
      controls.update();
    };
    mixer = new THREE.AnimationMixer(model);
    const clips = new Map(gltf.animations.map((c) => [c.name, c]));
    for (const b of buttons) {
      const clip = clips.get(b.dataset.animation);
      if (!clip) {
        b.title = "this LOD's export has no such animation";
        continue;
      }
      b.disabled = false;
      const faceOnly = clip.tracks.length > 0 && clip.tracks.every((t) => t.name.endsWith(".morphTargetInfluences"));
      b.addEventListener("click", () => {
        if (faceOnly) faceView(); else bodyView();
        mixer.stopAllAction();
        action = mixer.clipAction(clip);
        action.reset();
        action.setLoop(THREE.LoopOnce, 1);
        action.clampWhenFinished = true;
        action.play();
        action.time = parseFloat(b.dataset.start);
        end = Math.min(parseFloat(b.dataset.end), clip.duration);
        mixer.update(0);
        last = performance.now();
        box.dataset.state = "playing";
        box.dataset.sequence = b.dataset.sequence;
        buttons.forEach((x) => { x.disabled = true; });
      });
    }
    draw();
    performance.mark("arf-first-frame");
    box.dataset.readyMs = String(Math.round(performance.now()));
    box.dataset.state = "ready";
    status.textContent = "";
    requestAnimationFrame(frame);
  }, undefined, (err) => fallback(`the model did not load: ${err && err.message ? err.message : err}`));
}

start();
