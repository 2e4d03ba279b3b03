// The 3D view: the slave in the fulcrum frame F (origin at the incision, z into the body), the
// tissue block, the safety monitor's workspace boundary, the tool's force, and the master's
// handle beside the patient, turned into F by the master's base frame so that a hand motion and
// the tool's motion point the same way.

import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import type { Bodies, Hello, Pose, StateFrame, Vec3 } from "./protocol";

/** Where the master's handle is drawn, in F (m): beside the patient, outside the body. */
const HANDLE_ORIGIN = new THREE.Vector3(0.18, 0, -0.12);
/** Force arrows: metres drawn per newton. */
const ARROW_M_PER_N = 0.02;

const v3 = (x: Vec3) => new THREE.Vector3(x[0], x[1], x[2]);

function rotation(r: number[]): THREE.Matrix4 {
  const m = new THREE.Matrix4();
  m.set(r[0], r[1], r[2], 0, r[3], r[4], r[5], 0, r[6], r[7], r[8], 0, 0, 0, 0, 1);
  return m;
}

/** A cylinder kept between two points. */
class Rod {
  readonly mesh: THREE.Mesh;
  constructor(radius: number, color: number, parent: THREE.Object3D) {
    const g = new THREE.CylinderGeometry(radius, radius, 1, 16);
    this.mesh = new THREE.Mesh(g, new THREE.MeshStandardMaterial({ color, metalness: 0.3, roughness: 0.5 }));
    parent.add(this.mesh);
  }
  set(a: THREE.Vector3, b: THREE.Vector3) {
    const d = new THREE.Vector3().subVectors(b, a);
    const len = d.length();
    this.mesh.visible = len > 1e-9;
    if (!this.mesh.visible) return;
    this.mesh.position.copy(a).addScaledVector(d, 0.5);
    this.mesh.scale.set(1, len, 1);
    this.mesh.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), d.normalize());
  }
}

export class Scene {
  readonly renderer: THREE.WebGLRenderer;
  private readonly scene = new THREE.Scene();
  private readonly camera: THREE.PerspectiveCamera;
  private readonly controls: OrbitControls;
  /** Everything in F. */
  private readonly f = new THREE.Group();
  private readonly legs: Rod[];
  private readonly arm: Rod;
  private readonly shaft: Rod;
  private readonly jaws: Rod;
  private readonly tip: THREE.Mesh;
  private readonly target: THREE.Mesh;
  private readonly toolForce: THREE.ArrowHelper;
  /** The supervisory mode: the predicted tip (red) and the confirmed one (blue). */
  private readonly predicted: THREE.Mesh;
  private readonly confirmed: THREE.Mesh;
  private readonly handle: THREE.Mesh;
  private readonly hand: THREE.Mesh;
  private readonly handForce: THREE.ArrowHelper;
  private inclusion: THREE.Mesh | null = null;
  private boundary: THREE.Group | null = null;
  private tissue: THREE.Group | null = null;
  /** A setup's other arms: shaft, jaws, arm and the two legs each. */
  private readonly others = new Map<string, Rod[]>();
  private rFm = new THREE.Matrix4();
  private handleHome = new THREE.Vector3();

  constructor(private readonly canvas: HTMLCanvasElement) {
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio);
    this.scene.background = new THREE.Color(0x1b1f24);
    this.camera = new THREE.PerspectiveCamera(45, 1, 0.005, 5);
    // F z points into the body: down on the screen.
    this.camera.up.set(0, 0, -1);
    this.camera.position.set(0.55, -0.55, -0.45);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.target.set(0.05, 0, 0.05);
    this.controls.update();
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x404040, 2.0));
    const sun = new THREE.DirectionalLight(0xffffff, 1.5);
    sun.position.set(0.5, -0.5, -1);
    this.scene.add(sun);
    this.scene.add(this.f);
    // The body wall at z = 0, the incision at the origin, F's axes.
    const wall = new THREE.Mesh(
      new THREE.CircleGeometry(0.25, 48),
      new THREE.MeshStandardMaterial({ color: 0xd9a38c, transparent: true, opacity: 0.25, side: THREE.DoubleSide }),
    );
    this.f.add(wall);
    const trocar = new THREE.Mesh(new THREE.TorusGeometry(0.008, 0.002, 8, 24), new THREE.MeshStandardMaterial({ color: 0xcccccc }));
    this.f.add(trocar);
    this.f.add(new THREE.AxesHelper(0.05));
    this.legs = [new Rod(0.004, 0x5b8def, this.f), new Rod(0.004, 0x5b8def, this.f)];
    this.arm = new Rod(0.005, 0x7aa2f7, this.f);
    this.shaft = new Rod(0.0025, 0xc0c4cc, this.f);
    this.jaws = new Rod(0.0018, 0xf2a541, this.f);
    this.tip = new THREE.Mesh(new THREE.SphereGeometry(0.0025, 16, 8), new THREE.MeshStandardMaterial({ color: 0xf2a541 }));
    this.f.add(this.tip);
    this.target = new THREE.Mesh(
      new THREE.SphereGeometry(0.003, 12, 6),
      new THREE.MeshBasicMaterial({ color: 0x9ece6a, wireframe: true }),
    );
    this.f.add(this.target);
    const ghost = (color: number) => {
      const m = new THREE.Mesh(new THREE.SphereGeometry(0.0035, 12, 6), new THREE.MeshBasicMaterial({ color, wireframe: true }));
      m.visible = false;
      this.f.add(m);
      return m;
    };
    this.predicted = ghost(0xff5555);
    this.confirmed = ghost(0x5b8def);
    this.toolForce = new THREE.ArrowHelper(new THREE.Vector3(0, 0, -1), new THREE.Vector3(), 0.001, 0xff5555, 0.006, 0.004);
    this.f.add(this.toolForce);
    // The master's handle and the hand.
    this.handle = new THREE.Mesh(new THREE.BoxGeometry(0.012, 0.012, 0.04), new THREE.MeshStandardMaterial({ color: 0xbb9af7 }));
    this.f.add(this.handle);
    this.hand = new THREE.Mesh(new THREE.BoxGeometry(0.014, 0.014, 0.042), new THREE.MeshBasicMaterial({ color: 0xbb9af7, wireframe: true }));
    this.f.add(this.hand);
    this.handForce = new THREE.ArrowHelper(new THREE.Vector3(0, 0, -1), new THREE.Vector3(), 0.001, 0xff9e64, 0.006, 0.004);
    this.f.add(this.handForce);
    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
  }

  private resize() {
    const w = this.canvas.clientWidth, h = this.canvas.clientHeight;
    if (w === 0 || h === 0) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
  }

  /** The scene of a session: the boundary, the tissue, the master's frame. */
  setup(h: Hello) {
    this.rFm = rotation(h.r_fm);
    this.handleHome = v3(h.handle_home.p);
    if (this.boundary) this.f.remove(this.boundary);
    this.boundary = new THREE.Group();
    const half = (h.workspace.cone_half_angle_deg * Math.PI) / 180;
    const line = new THREE.LineBasicMaterial({ color: 0x73daca, transparent: true, opacity: 0.18 });
    for (const r of h.workspace.tip_distance) {
      // A spherical cap about F z (three's sphere has its pole on y: turned onto z).
      const cap = new THREE.SphereGeometry(r, 16, 3, 0, 2 * Math.PI, 0, half);
      const mesh = new THREE.LineSegments(new THREE.WireframeGeometry(cap), line);
      mesh.rotation.x = Math.PI / 2;
      this.boundary.add(mesh);
    }
    const [r0, r1] = h.workspace.tip_distance;
    for (let k = 0; k < 12; k++) {
      const a = (k / 12) * 2 * Math.PI;
      const d = new THREE.Vector3(Math.sin(half) * Math.cos(a), Math.sin(half) * Math.sin(a), Math.cos(half));
      const g = new THREE.BufferGeometry().setFromPoints([d.clone().multiplyScalar(r0), d.clone().multiplyScalar(r1)]);
      this.boundary.add(new THREE.Line(g, line));
    }
    for (const [, c, r] of h.workspace.forbidden) {
      const s = new THREE.Mesh(
        new THREE.SphereGeometry(r, 24, 12),
        new THREE.MeshStandardMaterial({ color: 0xf7768e, transparent: true, opacity: 0.3 }),
      );
      s.position.copy(v3(c));
      this.boundary.add(s);
    }
    this.f.add(this.boundary);
    if (this.tissue) this.f.remove(this.tissue);
    this.tissue = null;
    this.inclusion = null;
    if (h.tissue) {
      // A block under the surface: 80 mm square, 40 mm deep, along the inward normal.
      const t = h.tissue;
      const n = v3(t.surface_normal).normalize().negate();
      const group = new THREE.Group();
      const block = new THREE.Mesh(
        new THREE.BoxGeometry(0.08, 0.08, 0.04),
        new THREE.MeshStandardMaterial({ color: 0xb5546a, transparent: true, opacity: 0.55 }),
      );
      block.position.set(0, 0, 0.02);
      group.add(block);
      group.position.copy(v3(t.surface_point));
      group.quaternion.setFromUnitVectors(new THREE.Vector3(0, 0, 1), n);
      // The block is centred under the tool at home: its surface point sits on F z.
      this.f.add(group);
      this.tissue = group;
      const inc = new THREE.Mesh(
        new THREE.SphereGeometry(t.inclusion_radius, 24, 12),
        new THREE.MeshStandardMaterial({ color: 0xe0af68 }),
      );
      inc.position.copy(v3(t.inclusion_centre));
      inc.visible = false;
      this.f.add(inc);
      this.inclusion = inc;
    }
  }

  /** Shows or hides the tissue's inclusion. */
  showInclusion(on: boolean) {
    if (this.inclusion) this.inclusion.visible = on;
  }

  /** Where a master-frame point is drawn, in F. */
  private master(p: THREE.Vector3): THREE.Vector3 {
    return p.clone().sub(this.handleHome).applyMatrix4(this.rFm).add(HANDLE_ORIGIN);
  }

  private place(mesh: THREE.Object3D, pose: Pose) {
    mesh.position.copy(this.master(v3(pose.p)));
    mesh.quaternion.setFromRotationMatrix(this.rFm.clone().multiply(rotation(pose.r)));
  }

  /** The rods of another arm, made the first time it is seen. */
  private other(name: string): Rod[] {
    let rods = this.others.get(name);
    if (!rods) {
      rods = [
        new Rod(0.0025, 0x9aa5ce, this.f),
        new Rod(0.0018, 0xe0af68, this.f),
        new Rod(0.005, 0x565f89, this.f),
        new Rod(0.004, 0x565f89, this.f),
        new Rod(0.004, 0x565f89, this.f),
      ];
      this.others.set(name, rods);
    }
    return rods;
  }

  /** How many other arms are drawn. */
  get otherArms(): number {
    return this.others.size;
  }

  /** Whether the supervisory mode's two tips are drawn. */
  get predicting(): boolean {
    return this.predicted.visible && this.confirmed.visible;
  }

  /** Moves everything to a state frame. */
  update(s: StateFrame) {
    for (const o of s.others ?? []) {
      const [shaft, jaws, arm, leg0, leg1] = this.other(o.name);
      const b: Bodies = o.bodies;
      shaft.set(v3(b.shaft[0]), v3(b.shaft[1]));
      jaws.set(v3(b.jaws[0]), v3(b.jaws[1]));
      arm.set(v3(b.arm[0]), v3(b.arm[1]));
      leg0.set(v3(b.legs[0][0]), v3(b.legs[0][1]));
      leg1.set(v3(b.legs[1][0]), v3(b.legs[1][1]));
    }
    const b = s.bodies;
    this.legs[0].set(v3(b.legs[0][0]), v3(b.legs[0][1]));
    this.legs[1].set(v3(b.legs[1][0]), v3(b.legs[1][1]));
    this.arm.set(v3(b.arm[0]), v3(b.arm[1]));
    this.shaft.set(v3(b.shaft[0]), v3(b.shaft[1]));
    this.jaws.set(v3(b.jaws[0]), v3(b.jaws[1]));
    this.tip.position.copy(v3(s.tip));
    this.target.position.copy(v3(s.setpoint_tip));
    this.predicted.visible = this.confirmed.visible = s.prediction !== null;
    if (s.prediction) {
      this.predicted.position.copy(v3(s.prediction.predicted_tip));
      this.confirmed.position.copy(v3(s.prediction.confirmed_tip));
    }
    arrow(this.toolForce, v3(s.tip), v3(s.contact_force));
    this.place(this.handle, s.handle);
    this.place(this.hand, s.hand);
    const handForce = v3(s.hand_force).applyMatrix4(this.rFm);
    arrow(this.handForce, this.master(v3(s.handle.p)), handForce);
  }

  render() {
    this.controls.update();
    this.renderer.render(this.scene, this.camera);
  }
}

function arrow(a: THREE.ArrowHelper, at: THREE.Vector3, force: THREE.Vector3) {
  const n = force.length();
  a.visible = n > 0.02;
  if (!a.visible) return;
  a.position.copy(at);
  a.setDirection(force.clone().normalize());
  a.setLength(Math.max(n * ARROW_M_PER_N, 0.008), 0.006, 0.004);
}
