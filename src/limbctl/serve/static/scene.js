// The avatar in three.js, built from the server's scene description (limbctl.serve.live.describe):
// bodies of MuJoCo geoms, a translucent ghost of the reference pose, and two markers per joint (its
// flexor and extensor) coloured by activation. Shared by the live page and the self-contained replay.
import * as THREE from "three";

const REST = new THREE.Color(0.55, 0.6, 0.7);   // activation 0
const ACTIVE = new THREE.Color(0.9, 0.1, 0.05); // activation 1
const SATURATED = new THREE.Color(1.0, 0.85, 0.0);

function geometry(g) {
  const s = g.size;
  switch (g.type) {
    case "sphere": return new THREE.SphereGeometry(s[0], 20, 14);
    case "ellipsoid": return new THREE.SphereGeometry(1, 20, 14).scale(s[0], s[1], s[2]);
    case "capsule": return new THREE.CapsuleGeometry(s[0], 2 * s[1], 6, 16).rotateX(Math.PI / 2);
    case "cylinder": return new THREE.CylinderGeometry(s[0], s[0], 2 * s[1], 16).rotateX(Math.PI / 2);
    case "box": return new THREE.BoxGeometry(2 * s[0], 2 * s[1], 2 * s[2]);
    case "plane": return new THREE.PlaneGeometry(2 * (s[0] || 4), 2 * (s[1] || 4));
  }
  return null;
}

export function buildScene(canvas, desc) {
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: false, powerPreference: "low-power" });
  renderer.setPixelRatio(1);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0.93, 0.94, 0.96);
  const camera = new THREE.PerspectiveCamera(40, 1, 0.05, 50);
  camera.up.set(0, 0, 1);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x667788, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(2, -3, 4);
  scene.add(sun);

  const nb = desc.bodies.length;
  const bodies = [], ghosts = [];
  for (let b = 0; b < nb; b++) {
    const g = new THREE.Group(), h = new THREE.Group();
    scene.add(g); scene.add(h);
    bodies.push(g); ghosts.push(h);
  }
  const ghostMat = new THREE.MeshLambertMaterial({ color: 0x2a7fff, transparent: true, opacity: 0.22,
                                                   depthWrite: false, polygonOffset: true,
                                                   polygonOffsetFactor: 2, polygonOffsetUnits: 8 });
  // pushed behind the body: hidden where it coincides with it (no z-fighting), seen where they part
  for (const g of desc.geoms) {
    const geo = geometry(g);
    if (!geo) continue;
    const [r, gr, bl, a] = g.rgba;
    const mat = new THREE.MeshLambertMaterial({ color: new THREE.Color(r, gr, bl), transparent: a < 1,
                                                opacity: a });
    const mesh = new THREE.Mesh(geo, mat);
    mesh.position.set(...g.pos);
    mesh.quaternion.set(g.quat[1], g.quat[2], g.quat[3], g.quat[0]);
    if (g.body < 0) { scene.add(mesh); continue; }
    mesh.userData.body = g.body;
    bodies[g.body].add(mesh);
    const ghost = new THREE.Mesh(geo, ghostMat);
    ghost.position.copy(mesh.position); ghost.quaternion.copy(mesh.quaternion);
    ghosts[g.body].add(ghost);
  }
  const markerGeo = new THREE.SphereGeometry(0.022, 12, 8);
  const markers = desc.markers.map((m) => {
    const mat = new THREE.MeshBasicMaterial({ color: REST.clone(), depthTest: false });
    const mesh = new THREE.Mesh(markerGeo, mat);
    mesh.renderOrder = 2;
    mesh.position.set(...m.pos);
    bodies[m.body].add(mesh);
    return mesh;
  });

  // orbit: drag to turn, wheel to zoom, around the pelvis
  const view = { az: -0.6, el: 0.2, dist: 3.2, target: new THREE.Vector3(0, 0, 0.95) };
  function place() {
    const c = Math.cos(view.el);
    camera.position.set(view.target.x + view.dist * c * Math.cos(view.az),
                        view.target.y + view.dist * c * Math.sin(view.az),
                        view.target.z + view.dist * Math.sin(view.el));
    camera.lookAt(view.target);
  }
  let drag = null, dirty = true, lastMoved = false, ghostOn = true;
  canvas.addEventListener("pointerdown", (e) => { drag = { x: e.clientX, y: e.clientY, moved: false }; });
  window.addEventListener("pointerup", () => { lastMoved = !!(drag && drag.moved); drag = null; });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    if (Math.abs(dx) + Math.abs(dy) > 2) drag.moved = true;
    view.az -= dx * 0.01; view.el = Math.max(-1.4, Math.min(1.4, view.el + dy * 0.01));
    drag.x = e.clientX; drag.y = e.clientY; place(); dirty = true;
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    view.dist = Math.max(1, Math.min(12, view.dist * Math.exp(e.deltaY * 0.001))); place(); dirty = true;
  }, { passive: false });

  // adaptive resolution: where a frame takes long to draw (software WebGL, a weak GPU) the canvas is
  // drawn at a lower resolution, down to 0.5, so that frames keep up and a push shows at once; still
  // for 0.5 s, it is drawn once at full resolution
  let scale = 1, lastDraw = 0, drawMs = 16, lastChange = 0;
  function resize() {
    const w = Math.round((canvas.clientWidth || 640) * scale), h = Math.round((canvas.clientHeight || 480) * scale);
    if (canvas.width !== w || canvas.height !== h) {
      renderer.setSize(w, h, false);
      camera.aspect = w / h; camera.updateProjectionMatrix(); dirty = true;
    }
  }
  function adapt(now) {
    if (lastDraw) drawMs = 0.9 * drawMs + 0.1 * Math.min(now - lastDraw, 200);
    lastDraw = now;
    if (drawMs > 30 && scale > 0.5) { scale = Math.max(0.5, scale - 0.1); drawMs = 16; }
    else if (drawMs < 18 && scale < 1) { scale = Math.min(1, scale + 0.05); drawMs = 16; }
  }
  function setPoses(groups, poses, offset) {
    for (let b = 0; b < nb; b++) {
      const o = offset + 7 * b;
      groups[b].position.set(poses[o], poses[o + 1], poses[o + 2]);
      groups[b].quaternion.set(poses[o + 4], poses[o + 5], poses[o + 6], poses[o + 3]);
    }
    dirty = true;
  }
  const ray = new THREE.Raycaster();
  place();
  return {
    renderer, scene, camera, bodies, ghosts, markers,
    get scale() { return scale; },
    setPose(poses, offset = 0) { setPoses(bodies, poses, offset); },
    setGhost(poses, offset = 0) { setPoses(ghosts, poses, offset); },
    showGhost(on) { ghostOn = on; dirty = true; },
    // activation[i] in [0, 1] of muscle i; saturated[j]: joint j clipped (its two markers turn yellow)
    setActivation(act, saturated) {
      for (let i = 0; i < markers.length; i++) {
        const c = markers[i].material.color;
        if (saturated && saturated[i >> 1]) c.copy(SATURATED);
        else c.copy(REST).lerp(ACTIVE, Math.sqrt(Math.max(0, Math.min(1, act[i]))));  // sqrt: low levels visible
      }
      dirty = true;
    },
    // the body under a click on the canvas, or -1 (a drag does not pick)
    pick(e) {
      if (lastMoved) return -1;
      const r = canvas.getBoundingClientRect();
      ray.setFromCamera(new THREE.Vector2(((e.clientX - r.left) / r.width) * 2 - 1,
                                          -((e.clientY - r.top) / r.height) * 2 + 1), camera);
      const hit = ray.intersectObjects(bodies, true).find((h) => h.object.userData.body !== undefined);
      return hit ? hit.object.userData.body : -1;
    },
    render(force = false) {
      resize();
      // a ghost body within 5 mm and ~1 deg of the body is hidden: the two would z-fight
      for (let b = 0; b < nb; b++) {
        const g = ghosts[b], d = bodies[b];
        g.children.forEach((c) => { c.visible = ghostOn && (g.position.distanceTo(d.position) > 0.005 ||
                                                             Math.abs(g.quaternion.dot(d.quaternion)) < 0.99985); });
      }
      const now = performance.now();
      if (!dirty && scale < 1 && now - lastChange > 500) { scale = 1; resize(); }  // idle: one sharp frame
      if (dirty || force) { renderer.render(scene, camera); dirty = false; adapt(now); lastChange = now; return true; }
      lastDraw = 0;
      return false;
    },
  };
}
