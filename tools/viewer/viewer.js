// The bake viewer's page: loads ?gltf=URL with the MOZ_lightmap plugin, shows it unlit as an
// engine shows a lightmapped scene (albedo × lightmap × intensity / π + emission, what bake's
// preview.png shows), from report.json's preview camera at its exposure, with orbit controls.
// ?render: one frame at the preview's size and no controls; window.bakeRendered then holds the
// PNG (a data URL) for tools/viewer/render.mjs. Where the bake wrote probes.json, a grey sphere
// lit by the probes can be dragged through the scene (?sphere=x,y,z places it).
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { TransformControls } from 'three/addons/controls/TransformControls.js';
import { MozLightmap } from './moz-lightmap.js';
import { probeSphere } from './probe-sphere.js';

const params = new URLSearchParams(location.search);
const gltfUrl = params.get('gltf');
const rendering = params.has('render');
const status = document.getElementById('status');
const say = (text) => { status.textContent = text; };
if (rendering) document.body.classList.add('render');

// The unlit material: three's MeshBasicMaterial adds lightMap × lightMapIntensity / π to its
// indirect light and multiplies by the colour; the emission is added after.
function unlit(src) {
  const keep = (1 - (src.metalness ?? 0)) * (1 - (src.transmission ?? 0));
  const m = new THREE.MeshBasicMaterial({
    color: src.color.clone().multiplyScalar(keep),
    map: src.map,
    lightMap: src.lightMap,
    lightMapIntensity: src.lightMapIntensity,
    side: src.side,
    alphaTest: src.alphaTest,
    transparent: src.transparent,
    opacity: src.opacity,
  });
  const emission = src.emissive ? src.emissive.clone().multiplyScalar(src.emissiveIntensity ?? 1) : new THREE.Color(0, 0, 0);
  m.userData = { baseColor: m.color.clone(), map: src.map, emission, intensity: src.lightMapIntensity };
  m.onBeforeCompile = (shader) => {
    shader.uniforms.bakeEmission = { value: emission };
    m.userData.shader = shader;
    shader.fragmentShader = shader.fragmentShader
      .replace('void main() {', 'uniform vec3 bakeEmission;\nvoid main() {')
      .replace('vec3 outgoingLight = reflectedLight.indirectDiffuse;', 'vec3 outgoingLight = reflectedLight.indirectDiffuse + bakeEmission;');
  };
  return m;
}

// "baked": as above; "lightmap": the lightmap's irradiance alone (white, no texture, no emission,
// × π so that the picture shows irradiance × exposure).
function show(materials, what) {
  for (const m of materials) {
    const u = m.userData;
    const lightmap = what === 'lightmap';
    m.color.copy(lightmap ? new THREE.Color(1, 1, 1) : u.baseColor);
    m.map = lightmap ? null : u.map;
    m.lightMapIntensity = lightmap ? u.intensity * Math.PI : u.intensity;
    if (u.shader) u.shader.uniforms.bakeEmission.value = lightmap ? new THREE.Color(0, 0, 0) : u.emission;
    u.emissionNow = lightmap ? new THREE.Color(0, 0, 0) : u.emission;
    m.needsUpdate = true;
  }
}

function cameraFrom(view, box) {
  const size = box.getSize(new THREE.Vector3()).length() || 1;
  const eye = new THREE.Vector3(...view.position);
  const far = (eye.distanceTo(box.getCenter(new THREE.Vector3())) + size) * 2;
  let cam;
  const p = view.projection;
  if (p.orthographic) {
    const { xmag, ymag } = p.orthographic;
    cam = new THREE.OrthographicCamera(-xmag, xmag, ymag, -ymag, far / 1e5, far);
  } else {
    const { yfov, aspect } = p.perspective;
    cam = new THREE.PerspectiveCamera((yfov * 180) / Math.PI, aspect ?? view.width / view.height, far / 1e5, far);
  }
  const basis = new THREE.Matrix4().makeBasis(
    new THREE.Vector3(...view.right),
    new THREE.Vector3(...view.up),
    new THREE.Vector3(...view.back),
  );
  cam.position.copy(eye);
  cam.quaternion.setFromRotationMatrix(basis);
  cam.updateMatrixWorld();
  return cam;
}

async function main() {
  if (!gltfUrl) {
    say('no ?gltf= given');
    return;
  }
  const base = new URL(gltfUrl, location.href);
  const report = await fetch(new URL('report.json', base)).then((r) => (r.ok ? r.json() : null)).catch(() => null);
  const preview = report?.pictures?.preview;
  const view = preview?.view;
  const width = rendering && view ? view.width : innerWidth;
  const height = rendering && view ? view.height : innerHeight;

  const renderer = new THREE.WebGLRenderer({ antialias: !rendering, preserveDrawingBuffer: rendering });
  renderer.setPixelRatio(rendering ? 1 : devicePixelRatio);
  renderer.setSize(width, height);
  renderer.outputColorSpace = THREE.SRGBColorSpace;
  // preview.png: linear × exposure, clipped, sRGB encoded.
  renderer.toneMapping = THREE.LinearToneMapping;
  const stored = preview?.exposure ?? 1;
  renderer.toneMappingExposure = stored;
  document.body.appendChild(renderer.domElement);

  const loader = new GLTFLoader();
  loader.register((parser) => new MozLightmap(parser));
  const gltf = await loader.loadAsync(base.href);
  const scene = new THREE.Scene();
  scene.add(gltf.scene);
  const materials = [];
  let withLightmap = 0;
  gltf.scene.traverse((o) => {
    if (!o.isMesh) return;
    const list = Array.isArray(o.material) ? o.material : [o.material];
    const made = list.map((src) => {
      if (src.lightMap) withLightmap += 1;
      if (rendering && src.map) {
        // preview.png samples textures bilinearly without mipmaps: the render check does too.
        src.map.minFilter = THREE.LinearFilter;
        src.map.generateMipmaps = false;
        src.map.needsUpdate = true;
      }
      const m = unlit(src);
      materials.push(m);
      return m;
    });
    o.material = Array.isArray(o.material) ? made : made[0];
  });
  // The uniform --sky the bake saw, behind everything, at the same exposure (a clear colour is
  // not tone mapped: it is multiplied here).
  const sky = report?.settings?.sky ?? [0, 0, 0];
  const bg = new THREE.Color(...sky.map((c) => Math.min(1, c * stored)));
  scene.background = bg;

  const box = new THREE.Box3().setFromObject(gltf.scene);
  const fallback = {
    position: box.getCenter(new THREE.Vector3()).add(new THREE.Vector3(0, 0, box.getSize(new THREE.Vector3()).length())).toArray(),
    right: [1, 0, 0], up: [0, 1, 0], back: [0, 0, 1],
    projection: { perspective: { yfov: 0.8, aspect: width / height } }, width, height,
  };
  const camera = cameraFrom(view ?? fallback, box);
  const probed = await probeSphere(scene, base, box);
  const at = params.get('sphere');
  if (probed && at) probed.moveTo(at.split(',').map(Number));
  const probes = probed ? `; a sphere lit by ${probed.count} probes (drag it)` : '';
  say(`${materials.length} material(s), ${withLightmap} with a lightmap; exposure ${stored.toPrecision(4)}${probes}`);

  if (rendering) {
    renderer.render(scene, camera);
    window.bakeRendered = { png: renderer.domElement.toDataURL('image/png'), materials: materials.length, withLightmap };
    return;
  }
  // Orbit about the point straight ahead at the scene centre's distance (found before the
  // controls exist: they turn the camera towards their target as they are made).
  const ahead = new THREE.Vector3(0, 0, -1).applyQuaternion(camera.quaternion);
  const centre = box.getCenter(new THREE.Vector3());
  const target = camera.position.clone().add(ahead.multiplyScalar(camera.position.distanceTo(centre)));
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.copy(target);
  controls.update();
  if (probed) {
    const drag = new TransformControls(camera, renderer.domElement);
    drag.attach(probed.sphere);
    drag.addEventListener('dragging-changed', (e) => { controls.enabled = !e.value; });
    drag.addEventListener('objectChange', () => probed.moveTo(probed.sphere.position.toArray()));
    scene.add(drag.getHelper());
  }
  if (camera.isPerspectiveCamera) {
    camera.aspect = innerWidth / innerHeight;
    camera.updateProjectionMatrix();
  }
  const ev = document.getElementById('exposure');
  const evText = document.getElementById('ev');
  const expose = () => {
    const e = stored * 2 ** Number(ev.value);
    renderer.toneMappingExposure = e;
    scene.background = new THREE.Color(...sky.map((c) => Math.min(1, c * e)));
    evText.textContent = `${Number(ev.value) >= 0 ? '+' : ''}${Number(ev.value).toFixed(2)} EV`;
  };
  ev.addEventListener('input', expose);
  expose();
  for (const r of document.querySelectorAll('input[name=show]')) {
    r.addEventListener('change', () => show(materials, r.value));
  }
  addEventListener('resize', () => {
    renderer.setSize(innerWidth, innerHeight);
    if (camera.isPerspectiveCamera) {
      camera.aspect = innerWidth / innerHeight;
      camera.updateProjectionMatrix();
    }
  });
  renderer.setAnimationLoop(() => {
    controls.update();
    renderer.render(scene, camera);
  });
}

main().catch((e) => {
  say(`error: ${e.message ?? e}`);
  window.bakeRendered = { error: String(e.message ?? e) };
});
