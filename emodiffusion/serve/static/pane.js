// One face view: a canvas with its own renderer, camera, orbit controls and head.

import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

export class Pane {
  constructor(container) {
    this.container = container;
    this.canvas = container.querySelector("canvas");
    this.labelElement = container.querySelector(".pane-label");
    this.renderer = new THREE.WebGLRenderer({ canvas: this.canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0xeef0f3);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x8a7f78, 1.6));
    const key = new THREE.DirectionalLight(0xffffff, 1.8);
    key.position.set(1.5, 2, 3);
    this.scene.add(key);
    this.camera = new THREE.PerspectiveCamera(30, 1, 0.001, 100);
    this.controls = new OrbitControls(this.camera, this.canvas);
    this.controls.enableDamping = false;
    this.head = null;
    this.animation = null;
    this.frame = 0;
    this.needsRender = true; // set by anything that changes the picture except the frame
    this.renderedKey = null;
    this.controls.addEventListener("change", () => (this.needsRender = true));
    new ResizeObserver(() => this.resize()).observe(this.canvas);
    this.resize();
  }

  resize() {
    const { width, height } = this.canvas.getBoundingClientRect();
    if (width < 1 || height < 1) return;
    this.renderer.setSize(width, height, false);
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
    this.needsRender = true;
  }

  setHead(head) {
    if (this.head) this.scene.remove(this.head.object);
    this.head = head;
    this.scene.add(head.object);
    this.frameHead();
    this.needsRender = true;
  }

  // Point the camera at the head's face (+z is the front in glTF), whatever its size.
  frameHead() {
    const box = new THREE.Box3().setFromObject(this.head.object);
    const size = box.getSize(new THREE.Vector3());
    const center = box.getCenter(new THREE.Vector3());
    const radius = Math.max(size.x, size.y, size.z) / 2 || 1;
    const distance = radius / Math.tan(THREE.MathUtils.degToRad(this.camera.fov / 2)) * 1.15;
    this.camera.position.set(center.x, center.y, center.z + distance);
    this.camera.near = distance / 100;
    this.camera.far = distance * 100;
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(center);
    this.controls.update();
  }

  setLabel(text) {
    this.labelElement.textContent = text;
  }

  render() {
    this.renderer.render(this.scene, this.camera);
    this.needsRender = false;
  }
}
