// The avatar in three.js, built from the server's scene description (limbctl.serve.live.describe):
// bodies of MuJoCo geoms, a translucent ghost of the reference pose, and two markers per joint (its
// flexor and extensor) coloured by activation. Shared by the live page and the self-contained replay.
// A MuJoCo muscle model's scene (limbctl.serve.live_model.describe_muscle_model) adds optional fields,
// drawn when present: meshes (int16 vertices, uint16/32 faces, base64), pose0 (every body's pose; frames
// then carry only the bodies in moving), strands (each muscle's tendon path, see setTendons) and camera.
import * as THREE from "three";

const REST = new THREE.Color(0.55, 0.6, 0.7);   // activation 0
const ACTIVE = new THREE.Color(0.9, 0.1, 0.05); // activation 1
const SATURATED = new THREE.Color(1.0, 0.85, 0.0);

function b64(s) { return Uint8Array.from(atob(s), (c) => c.charCodeAt(0)).buffer; }

function meshGeometry(m) {
  const q = new Int16Array(b64(m.vert)), pos = new Float32Array(q.length);
  for (let i = 0; i < q.length; i++) pos[i] = m.offset[i % 3] + q[i] * m.scale[i % 3];
  const geo = new THREE.BufferGeometry();
  geo.setAttribute("position", new THREE.BufferAttribute(pos, 3));
  const f = b64(m.face);
  geo.setIndex(new THREE.BufferAttribute(m.index === "u32" ? new Uint32Array(f) : new Uint16Array(f), 1));
  geo.computeVertexNormals();
  return geo;
}

function geometry(g, desc) {
  const s = g.size;
  switch (g.type) {
    case "mesh": {
      const cache = desc._meshGeo || (desc._meshGeo = []);
      return cache[g.mesh] || (cache[g.mesh] = meshGeometry(desc.meshes[g.mesh]));
    }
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
    const geo = geometry(g, desc);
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

  // every body's pose once (a model's frames carry only its moving bodies: desc.moving)
  const order = desc.moving || bodies.map((_, b) => b);
  if (desc.pose0) {
    desc.pose0.forEach((p, b) => {
      for (const grp of [bodies[b], ghosts[b]]) { grp.position.set(p[0], p[1], p[2]); grp.quaternion.set(p[4], p[5], p[6], p[3]); }
    });
  }
  // a model's muscles: one thin cylinder per segment of each tendon path, coloured by the muscle's activation
  let tendons = null;
  if (desc.strands && desc.max_points > 0) {
    const cyl = new THREE.CylinderGeometry(1, 1, 1, 8, 1, true);
    tendons = new THREE.InstancedMesh(cyl, new THREE.MeshLambertMaterial({ color: 0xffffff }), desc.max_points);
    tendons.count = 0;
    tendons.frustumCulled = false;
    tendons.setColorAt(0, REST);
    scene.add(tendons);
  }

  // orbit: drag to turn, wheel to zoom, around the pelvis (or the model's camera target)
  const view = { az: -0.6, el: 0.2, dist: 3.2, target: new THREE.Vector3(0, 0, 0.95) };
  if (desc.camera) { view.target.set(...desc.camera.target); view.dist = desc.camera.dist; view.az = -1.2; }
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
    view.dist = Math.max(desc.camera ? 0.2 : 1, Math.min(12, view.dist * Math.exp(e.deltaY * 0.001))); place(); dirty = true;
  }, { passive: false });

  // adaptive resolution: where a frame takes long to draw (software WebGL, a weak GPU) the canvas is
  // drawn at a lower resolution, down to 0.5, so that frames keep up and a push shows at once; still
  // for 0.5 s, it is drawn once at full resolution (drawnScale: the scale of the picture on the canvas)
  let scale = 1, drawnScale = 1, lastDraw = 0, drawMs = 16, lastChange = 0;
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
    for (let i = 0; i < order.length; i++) {
      const o = offset + 7 * i, b = order[i];
      groups[b].position.set(poses[o], poses[o + 1], poses[o + 2]);
      groups[b].quaternion.set(poses[o + 4], poses[o + 5], poses[o + 6], poses[o + 3]);
    }
    dirty = true;
  }
  const tmp = { a: new THREE.Vector3(), b: new THREE.Vector3(), d: new THREE.Vector3(), up: new THREE.Vector3(0, 1, 0),
                m: new THREE.Matrix4(), q: new THREE.Quaternion(), s: new THREE.Vector3(), c: new THREE.Color() };
  const ray = new THREE.Raycaster();
  place();
  return {
    renderer, scene, camera, bodies, ghosts, markers,
    get scale() { return drawnScale; },  // of the picture last drawn: 1 full resolution, down to 0.5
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
    // a model's tendon paths: points (int16 triples, desc.point_origin + desc.point_step * p [m]) strand after
    // strand, counts[k] points in strand k; act[i], saturated[i] of muscle i (desc.strands[k].muscle)
    setTendons(points, counts, act, saturated) {
      if (!tendons) return;
      const o = desc.point_origin, st = desc.point_step;
      let p = 0, n = 0;
      const at = (i, v) => v.set(o[0] + points[3 * i] * st, o[1] + points[3 * i + 1] * st, o[2] + points[3 * i + 2] * st);
      for (let k = 0; k < counts.length; k++) {
        const mu = desc.strands[k].muscle, r = Math.max(desc.strands[k].width, 0.0015);
        const c = tmp.c;
        if (mu < 0) c.copy(REST);
        else if (saturated && saturated[mu]) c.copy(SATURATED);
        else c.copy(REST).lerp(ACTIVE, Math.sqrt(Math.max(0, Math.min(1, act[mu]))));
        for (let j = 0; j + 1 < counts[k]; j++) {
          at(p + j, tmp.a); at(p + j + 1, tmp.b);
          tmp.d.subVectors(tmp.b, tmp.a);
          const len = tmp.d.length();
          if (len < 1e-6 || n >= desc.max_points) continue;
          tmp.q.setFromUnitVectors(tmp.up, tmp.d.divideScalar(len));
          tmp.m.compose(tmp.a.add(tmp.b).multiplyScalar(0.5), tmp.q, tmp.s.set(r, len, r));
          tendons.setMatrixAt(n, tmp.m); tendons.setColorAt(n, c); n++;
        }
        p += counts[k];
      }
      tendons.count = n;
      tendons.instanceMatrix.needsUpdate = true;
      if (tendons.instanceColor) tendons.instanceColor.needsUpdate = true;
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
      if (!dirty && drawnScale < 1 && now - lastChange > 500) { scale = 1; resize(); dirty = true; }  // idle: one sharp frame
      if (dirty || force) {
        drawnScale = scale; renderer.render(scene, camera); dirty = false; adapt(now); lastChange = now; return true;
      }
      lastDraw = 0;
      return false;
    },
  };
}
