// The faces the page shows. Both kinds take influences by canonical ARKit name and report back
// what the face shows now (window.viewerState reads that):
//  - MorphHead: any three.js object whose meshes carry morph targets with ARKit names (the
//    built-in head GLB the server makes, or the mesh of a loaded .glb), matched case-insensitively.
//  - ProceduralHead: a simple face built from three.js primitives, used when no GLB head is
//    available, whose parts move with the jaw, lips, lids, eyes, brows, cheeks and nose channels.

import * as THREE from "three";

export class MorphHead {
  constructor(object, book, kind) {
    this.object = object;
    this.kind = kind;
    this.slots = new Map(); // canonical name -> [[mesh, index], ...]
    object.traverse((node) => {
      if (!node.isMesh || !node.morphTargetDictionary) return;
      for (const [raw, index] of Object.entries(node.morphTargetDictionary)) {
        const name = book.canonical(raw);
        if (name === null) continue;
        if (!this.slots.has(name)) this.slots.set(name, []);
        this.slots.get(name).push([node, index]);
      }
    });
  }

  get names() {
    return [...this.slots.keys()];
  }

  apply(influences) {
    for (const [name, slots] of this.slots) {
      const value = influences.get(name) ?? 0;
      for (const [mesh, index] of slots) mesh.morphTargetInfluences[index] = value;
    }
  }

  // What the meshes hold now (the first mesh that has each name).
  read() {
    const out = {};
    for (const [name, slots] of this.slots) {
      const [mesh, index] = slots[0];
      out[name] = mesh.morphTargetInfluences[index];
    }
    return out;
  }
}

const SKIN = 0xe0b49a;
const LIP = 0xb5575a;

function material(color, extra = {}) {
  return new THREE.MeshStandardMaterial({ color, roughness: 0.7, metalness: 0.0, ...extra });
}

// One eye: white ball, iris and pupil that turn with eyeLook*, and two lids that close with blink.
function buildEye(sign) {
  const eye = new THREE.Group();
  eye.position.set(sign * 0.31, 0.18, 0.78);
  const ball = new THREE.Group();
  ball.add(new THREE.Mesh(new THREE.SphereGeometry(0.13, 24, 16), material(0xf7f7f2)));
  const iris = new THREE.Mesh(new THREE.CircleGeometry(0.065, 24), material(0x4a6b8a));
  iris.position.z = 0.128;
  const pupil = new THREE.Mesh(new THREE.CircleGeometry(0.03, 16), material(0x111111));
  pupil.position.z = 0.131;
  ball.add(iris, pupil);
  eye.add(ball);
  // Lids: hemispherical shells just outside the ball, rotated about the eye's x axis.
  const lidGeometry = new THREE.SphereGeometry(0.145, 24, 12, 0, Math.PI * 2, 0, Math.PI / 2);
  const upper = new THREE.Mesh(lidGeometry, material(SKIN, { side: THREE.DoubleSide }));
  const lower = new THREE.Mesh(lidGeometry, material(SKIN, { side: THREE.DoubleSide }));
  eye.add(upper, lower);
  return { eye, ball, upper, lower };
}

function buildBrow(sign) {
  const brow = new THREE.Mesh(new THREE.BoxGeometry(0.3, 0.05, 0.06), material(0x4b3621));
  brow.position.set(sign * 0.3, 0.42, 0.8);
  return brow;
}

export class ProceduralHead {
  constructor() {
    this.kind = "procedural";
    this.object = new THREE.Group();
    this.values = {};
    const skull = new THREE.Mesh(new THREE.SphereGeometry(1, 48, 32), material(SKIN));
    skull.scale.set(0.82, 1.05, 0.9);
    this.object.add(skull);
    this.eyes = { left: buildEye(1), right: buildEye(-1) };
    this.brows = { left: buildBrow(1), right: buildBrow(-1) };
    this.object.add(this.eyes.left.eye, this.eyes.right.eye, this.brows.left, this.brows.right);
    this.nose = new THREE.Mesh(new THREE.ConeGeometry(0.09, 0.28, 16), material(SKIN));
    this.nose.position.set(0, -0.02, 0.92);
    this.nose.rotation.x = Math.PI / 2.3;
    this.object.add(this.nose);
    this.cheeks = [1, -1].map((sign) => {
      const cheek = new THREE.Mesh(new THREE.SphereGeometry(0.16, 20, 14), material(0xe3a898));
      cheek.position.set(sign * 0.42, -0.22, 0.62);
      this.object.add(cheek);
      return cheek;
    });
    // The jaw: chin and lower lip hang from a hinge behind the mouth and rotate open.
    this.jaw = new THREE.Group();
    this.jaw.position.set(0, -0.2, 0.1);
    const chin = new THREE.Mesh(new THREE.SphereGeometry(0.34, 24, 16), material(SKIN));
    chin.scale.set(1.25, 0.7, 1);
    chin.position.set(0, -0.5, 0.32);
    this.jaw.add(chin);
    this.object.add(this.jaw);
    this.mouthInside = new THREE.Mesh(new THREE.BufferGeometry(), material(0x3a1418, { side: THREE.DoubleSide }));
    this.upperLip = new THREE.Mesh(new THREE.BufferGeometry(), material(LIP));
    this.lowerLip = new THREE.Mesh(new THREE.BufferGeometry(), material(LIP));
    this.object.add(this.mouthInside, this.upperLip, this.lowerLip);
    this.apply(new Map());
  }

  get names() {
    return null; // every channel: the face shows what it is given
  }

  apply(influences) {
    const v = (name) => influences.get(name) ?? 0;
    this.values = Object.fromEntries(influences);
    this._eyes(v);
    this._brows(v);
    this._mouth(v);
    for (const [i, side] of ["Left", "Right"].entries()) {
      const puff = 1 + 0.35 * v("cheekPuff");
      this.cheeks[i].scale.set(puff, 1 + 0.2 * v(`cheekSquint${side}`), puff);
      this.cheeks[i].position.y = -0.22 + 0.06 * v(`cheekSquint${side}`) + 0.04 * v(`mouthSmile${side}`);
    }
    this.nose.position.y = -0.02 + 0.03 * (v("noseSneerLeft") + v("noseSneerRight")) / 2;
    this.nose.rotation.z = 0.15 * (v("noseSneerRight") - v("noseSneerLeft"));
  }

  read() {
    return { ...this.values };
  }

  _eyes(v) {
    for (const [key, side, sign] of [["left", "Left", 1], ["right", "Right", -1]]) {
      const { ball, upper, lower } = this.eyes[key];
      // Look: "in" is toward the nose; the character's left eye looks in toward -x.
      const yaw = 0.5 * (v(`eyeLookOut${side}`) - v(`eyeLookIn${side}`)) * sign;
      const pitch = 0.45 * (v(`eyeLookDown${side}`) - v(`eyeLookUp${side}`));
      ball.rotation.set(pitch, yaw, 0);
      const blink = Math.min(1, v(`eyeBlink${side}`) + 0.35 * v(`eyeSquint${side}`));
      const wide = v(`eyeWide${side}`);
      // Upper lid: open = rotated back over the top (-x), closed = down over the front.
      upper.rotation.x = -0.9 - 0.3 * wide + 2.2 * blink;
      lower.rotation.x = Math.PI + 1.25 - 0.35 * v(`eyeSquint${side}`) - 0.2 * blink;
    }
  }

  _brows(v) {
    for (const [key, side, sign] of [["left", "Left", 1], ["right", "Right", -1]]) {
      const brow = this.brows[key];
      const inner = 0.1 * v("browInnerUp") - 0.07 * v(`browDown${side}`);
      const outer = 0.1 * v(`browOuterUp${side}`) - 0.03 * v(`browDown${side}`);
      brow.position.y = 0.42 + (inner + outer) / 2;
      // Tilt so the inner end (toward x = 0) follows `inner` and the outer end `outer`.
      brow.rotation.z = sign * Math.atan2(outer - inner, 0.3);
      brow.position.x = sign * (0.3 - 0.02 * v(`browDown${side}`));
    }
  }

  _mouth(v) {
    const open = v("jawOpen");
    const jawDrop = open * (1 - 0.8 * v("mouthClose"));
    this.jaw.rotation.x = 0.15 * jawDrop;
    this.jaw.position.y = -0.2 - 0.12 * jawDrop;
    this.jaw.rotation.y = 0.12 * (v("jawLeft") - v("jawRight"));
    this.jaw.position.z = 0.1 + 0.06 * v("jawForward");
    // Lip curves from the character's right corner (-x) to the left one (+x).
    const pucker = Math.max(v("mouthPucker"), v("mouthFunnel"));
    const stretch = (side) => 0.05 * v(`mouthStretch${side}`) + 0.05 * v(`mouthSmile${side}`) + 0.03 * v(`mouthDimple${side}`);
    const shift = 0.08 * (v("mouthLeft") - v("mouthRight")) + 0.1 * (v("jawLeft") - v("jawRight"));
    const halfWidth = 0.26 * (1 - 0.45 * pucker);
    const corner = (side, sign) => new THREE.Vector3(
      sign * (halfWidth + stretch(side)) + shift,
      -0.42 + 0.07 * v(`mouthSmile${side}`) - 0.07 * v(`mouthFrown${side}`),
      0.79,
    );
    const right = corner("Right", -1);
    const left = corner("Left", 1);
    const press = 0.5 * (v("mouthPressLeft") + v("mouthPressRight"));
    const gap = 0.24 * open * (1 - 0.8 * v("mouthClose")) + 0.08 * v("mouthFunnel");
    const upperY = -0.4 + 0.04 * (v("mouthUpperUpLeft") + v("mouthUpperUpRight")) + 0.02 * v("mouthShrugUpper") - 0.02 * press;
    const lowerY = -0.44 - gap - 0.05 * (v("mouthLowerDownLeft") + v("mouthLowerDownRight")) + 0.02 * v("mouthShrugLower") + 0.02 * press;
    const forward = 0.06 * pucker;
    const thickness = (roll) => 0.05 * (1 - 0.7 * roll) * (1 - 0.5 * press);
    const mid = (y) => new THREE.Vector3(shift, y, 0.87 + forward);
    const upperCurve = new THREE.CatmullRomCurve3([right, mid(upperY), left]);
    const lowerCurve = new THREE.CatmullRomCurve3([right, mid(lowerY), left]);
    this._setGeometry(this.upperLip, new THREE.TubeGeometry(upperCurve, 24, thickness(v("mouthRollUpper")), 8));
    this._setGeometry(this.lowerLip, new THREE.TubeGeometry(lowerCurve, 24, thickness(v("mouthRollLower")), 8));
    this._setGeometry(this.mouthInside, ribbonBetween(upperCurve, lowerCurve, 24));
  }

  _setGeometry(mesh, geometry) {
    mesh.geometry.dispose();
    mesh.geometry = geometry;
  }
}

// A strip of triangles filling the space between two curves (the open mouth).
function ribbonBetween(a, b, segments) {
  const positions = [];
  const pa = a.getPoints(segments);
  const pb = b.getPoints(segments);
  for (let i = 0; i < segments; i++) {
    const quad = [pa[i], pb[i], pa[i + 1], pa[i + 1], pb[i], pb[i + 1]];
    for (const p of quad) positions.push(p.x, p.y, p.z - 0.012);
  }
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.Float32BufferAttribute(positions, 3));
  geometry.computeVertexNormals();
  return geometry;
}
