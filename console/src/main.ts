// The operator console: one WebSocket to `fulcrum console`, the state drawn as it arrives, the
// operator's buttons, keys, pad drags and gamepad sent as requests (docs/console.md).

import { Scene } from "./scene";
import { Strip } from "./plots";
import type { Hello, History, Request, ServerMessage, StateFrame, Vec3 } from "./protocol";

/** Hand speed of a held key (m/s) and turn rate (rad/s). */
const KEY_SPEED = 0.04;
const KEY_TURN = 0.8;
/** Pad drags: hand speed per pixel from where the drag began (m/s), and the most. */
const PAD_GAIN = 4e-4;
const PAD_MAX = 0.1;
/** How often a held motion is sent (ms): well inside the console's dead-man time. */
const MOVE_EVERY_MS = 50;
const RECONNECT_MS = 1000;

/** What the tests (and a curious operator in the devtools) read. */
interface Exposed {
  hello: Hello | null;
  last: StateFrame | null;
  connected: boolean;
  connects: number;
  reconnects: number;
  wsRttMs: number | null;
  messages: string[];
  /** Other arms the 3D view draws (a setup's replay). */
  otherArms: number;
  /** Whether the 3D view draws the supervisory mode's predicted and confirmed tips. */
  predicting: boolean;
  /** The tactile display's largest pressure drawn (kPa). */
  tactilePeakKpa: number;
}
const exposed: Exposed = { hello: null, last: null, connected: false, connects: 0, reconnects: 0, wsRttMs: null, messages: [], otherArms: 0, predicting: false, tactilePeakKpa: 0 };
(window as unknown as { fulcrum: Exposed }).fulcrum = exposed;

const $ = <T extends HTMLElement>(id: string) => document.getElementById(id) as T;

const scene = new Scene($<HTMLCanvasElement>("view"));
const jointStrips: Strip[] = [];
const forceStrip = new Strip($("force"), "contact force |F| (N) red, on the hand green", [
  { label: "tool", color: "#f7768e" },
  { label: "hand", color: "#9ece6a" },
]);
const rttStrip = new Strip($("rtt"), "round trip (ms): link blue, page-console orange", [
  { label: "link", color: "#7aa2f7" },
  { label: "page", color: "#ff9e64" },
]);

let ws: WebSocket | null = null;
let pingId = 0;
const pingSent = new Map<number, number>();

function send(r: Request) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(r));
}

function log(text: string, kind = "") {
  const li = document.createElement("li");
  li.textContent = text;
  if (kind) li.className = kind;
  const list = $("events");
  list.prepend(li);
  while (list.children.length > 200) list.lastChild?.remove();
}

function setupJoints(h: Hello) {
  const box = $("joints");
  box.replaceChildren();
  jointStrips.length = 0;
  h.joints.forEach((name, k) => {
    const c = document.createElement("canvas");
    c.className = "strip";
    box.append(c);
    const angular = k >= 3 && k <= 5;
    const unit = angular ? "deg" : "mm";
    jointStrips.push(
      new Strip(c, `${name} (${unit})`, [
        { label: "setpoint", color: "#9ece6a" },
        { label: "measured", color: "#7aa2f7" },
      ], angular ? 180 / Math.PI : 1000),
    );
  });
}

function onHello(h: Hello) {
  exposed.hello = h;
  $("role").textContent = h.role;
  $("robot").textContent = h.robot;
  const lo = h.scale_range[0], hi = h.scale_range[1];
  const scale = $<HTMLInputElement>("scale");
  scale.min = String(lo);
  scale.max = String(hi);
  scene.setup(h);
  scene.showInclusion($<HTMLInputElement>("inclusion").checked);
  setupJoints(h);
  const observer = h.role !== "operator";
  for (const b of document.querySelectorAll<HTMLButtonElement>("aside button")) b.disabled = observer;
  const replay = h.replay;
  $("replay").hidden = !replay;
  $("controls").hidden = !!replay;
  $("hand").hidden = !!replay;
  if (replay) {
    const tl = $<HTMLInputElement>("timeline");
    tl.min = String(replay.start_s);
    tl.max = String(replay.end_s);
    $("replay-file").textContent = `${replay.file}${replay.scenario ? ` (${replay.scenario})` : ""}: ${(replay.end_s - replay.start_s).toFixed(1)} s`;
  }
}

function onHistory(h: History) {
  for (const s of jointStrips) s.clear();
  h.t.forEach((t, i) => jointStrips.forEach((s, k) => s.push(t, [h.setpoint[i][k], h.measured[i][k]])));
}

function onState(s: StateFrame) {
  exposed.last = s;
  const st = $("state");
  st.textContent = s.state;
  st.dataset.state = s.state;
  const flags = [s.homed ? "homed" : s.busy ? "homing" : "not homed", s.engaged ? "engaged" : "disengaged"];
  if (s.clutch) flags.push("clutch");
  if (!s.powered) flags.push("power off");
  $("flags").textContent = flags.join(" · ");
  $("scale-value").textContent = s.scale.toFixed(2);
  const scale = $<HTMLInputElement>("scale");
  if (document.activeElement !== scale) scale.value = String(s.scale);
  $("clutch").classList.toggle("held", s.clutch);
  scene.update(s);
  exposed.otherArms = scene.otherArms;
  exposed.predicting = scene.predicting;
  drawTactile(s.tactile ?? []);
  const pr = $("prediction");
  pr.hidden = s.prediction === null;
  if (s.prediction) {
    const [p, c] = [s.prediction.predicted_tip, s.prediction.confirmed_tip];
    const ahead = Math.hypot(p[0] - c[0], p[1] - c[1], p[2] - c[2]) * 1e3;
    const goals = s.prediction.goals === null ? "" : `, ${s.prediction.goals} goals sent`;
    pr.textContent = `supervisory: predicted tip (red) ${ahead.toFixed(1)} mm ahead of the confirmed (blue)${goals}`;
  }
  if (s.playing !== null) {
    const tl = $<HTMLInputElement>("timeline");
    if (!scrubbing) tl.value = String(s.t);
    $("replay-time").textContent = `${s.t.toFixed(2)} s`;
    $("play").textContent = s.playing ? "Pause" : "Play";
    playing = s.playing;
  }
  s.setpoint.forEach((sp, k) => jointStrips[k]?.push(s.t, [sp, s.measured[k]]));
  const norm = (v: Vec3) => Math.hypot(v[0], v[1], v[2]);
  forceStrip.push(s.t, [norm(s.contact_force), norm(s.hand_force)]);
  rttStrip.push(s.t, [s.link_rtt_ms, exposed.wsRttMs]);
  for (const e of s.events) log(`${e.time_s.toFixed(3)} s  ${describe(e)}`);
  for (const e of s.safety) log(`${e.time_s.toFixed(3)} s  SAFETY ${e.check} on ${e.what}: ${e.value.toPrecision(3)} (limit ${e.limit.toPrecision(3)}) -> ${e.response}`, "safety");
  for (const n of s.notes) log(n, "note");
  const c = s.stats;
  const stop = s.stop ? ` · last stop applied ${s.stop.cycles_after_arrival} cycle(s), ${s.stop.latency_ms.toFixed(2)} ms after it arrived` : "";
  $("counts").textContent = `t ${s.t.toFixed(1)} s · pages ${s.clients} · requests ${c.accepted} applied, ${c.malformed} malformed, ${c.oversized} oversized, ${c.refused} refused${stop}`;
}

/** The tactile display: each taxel a cell, its shade the pressure over the largest one now (the
 * finger feels where the tissue presses, not the scale); the largest in kPa beside it. */
function drawTactile(p: number[]) {
  const canvas = $<HTMLCanvasElement>("tactile");
  const ctx = canvas.getContext("2d");
  if (!ctx || p.length !== 16) return;
  const peak = Math.max(0, ...p);
  exposed.tactilePeakKpa = peak / 1e3;
  const cell = canvas.width / 4;
  for (let i = 0; i < 16; i++) {
    const level = peak > 0 ? Math.round(255 * Math.min(1, p[i] / peak)) : 0;
    ctx.fillStyle = `rgb(${level}, ${Math.round(level * 0.45)}, ${Math.round(40 + level * 0.2)})`;
    ctx.fillRect((i % 4) * cell, Math.floor(i / 4) * cell, cell - 1, cell - 1);
  }
  $("tactile-peak").textContent = peak > 0 ? `peak ${(peak / 1e3).toFixed(1)} kPa` : "no contact";
}

function describe(e: { event: string; [k: string]: unknown }): string {
  const rest = Object.entries(e).filter(([k]) => !["event", "time_s", "cycle"].includes(k));
  return rest.length ? `${e.event} ${rest.map(([k, v]) => `${k}=${typeof v === "object" ? JSON.stringify(v) : String(v)}`).join(" ")}` : e.event;
}

function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const socket = new WebSocket(`${proto}//${location.host}/ws`);
  ws = socket;
  socket.onopen = () => {
    exposed.connected = true;
    exposed.connects += 1;
    const again = exposed.connects > 1;
    if (again) exposed.reconnects += 1;
    const conn = $("connection");
    conn.dataset.ok = "true";
    conn.textContent = again ? `reconnected (${exposed.reconnects})` : "connected";
    if (again) log(`reconnected to the console (${exposed.reconnects})`, "note");
  };
  socket.onmessage = (ev) => {
    let m: ServerMessage;
    try {
      m = JSON.parse(String(ev.data)) as ServerMessage;
    } catch {
      return;
    }
    switch (m.type) {
      case "hello": onHello(m); break;
      case "state": onState(m); break;
      case "history": onHistory(m); break;
      case "pong": {
        const at = pingSent.get(m.id);
        if (at !== undefined) exposed.wsRttMs = performance.now() - at;
        pingSent.delete(m.id);
        break;
      }
      case "error":
      case "refused":
        exposed.messages.push(m.message);
        log(`${m.type}: ${m.message}`, "note");
        break;
    }
  };
  socket.onclose = () => {
    if (ws === socket) ws = null;
    exposed.connected = false;
    const conn = $("connection");
    conn.dataset.ok = "false";
    conn.textContent = "disconnected: reconnecting";
    setTimeout(connect, RECONNECT_MS);
  };
}

// Replay: the timeline scrubs, the button plays and holds.
let scrubbing = false;
let playing = true;
const timeline = $<HTMLInputElement>("timeline");
timeline.addEventListener("pointerdown", () => (scrubbing = true));
timeline.addEventListener("pointerup", () => (scrubbing = false));
timeline.addEventListener("input", () => send({ op: "seek", t: Number(timeline.value) }));
$("play").addEventListener("click", () => send({ op: "play", playing: !playing }));

// Buttons.
const press = (id: string, op: Request["op"]) => $(id).addEventListener("click", () => send({ op } as Request));
press("enable", "enable");
press("home", "home");
press("engage", "engage");
press("disengage", "disengage");
press("pause", "pause");
press("resume", "resume");
press("disable", "disable");
press("restart", "restart");
const estop = () => {
  send({ op: "stop" });
  log("EMERGENCY STOP pressed", "safety");
};
$("estop").addEventListener("click", estop);
const clutch = $("clutch");
clutch.addEventListener("pointerdown", () => send({ op: "clutch", pressed: true }));
clutch.addEventListener("pointerup", () => send({ op: "clutch", pressed: false }));
clutch.addEventListener("pointerleave", () => send({ op: "clutch", pressed: false }));
// The supervisory mode's mark button: its press makes the handle's pose the next goal.
const mark = $("mark");
mark.addEventListener("pointerdown", () => send({ op: "mark", pressed: true }));
mark.addEventListener("pointerup", () => send({ op: "mark", pressed: false }));
mark.addEventListener("pointerleave", () => send({ op: "mark", pressed: false }));
$<HTMLInputElement>("scale").addEventListener("change", (e) => send({ op: "scale", value: Number((e.target as HTMLInputElement).value) }));
$<HTMLInputElement>("grip").addEventListener("input", (e) => send({ op: "grip", value: Number((e.target as HTMLInputElement).value) }));
$<HTMLInputElement>("inclusion").addEventListener("change", (e) => scene.showInclusion((e.target as HTMLInputElement).checked));

// The hand: keys held, the pad dragged, a gamepad's sticks.
const held = new Set<string>();
let grip = 0;
const KEYS: Record<string, [number, number]> = {
  ArrowRight: [0, 1], ArrowLeft: [0, -1], ArrowUp: [1, 1], ArrowDown: [1, -1], KeyR: [2, 1], KeyF: [2, -1],
  KeyL: [5, 1], KeyJ: [5, -1], KeyI: [3, 1], KeyK: [3, -1], KeyO: [4, 1], KeyU: [4, -1],
};
window.addEventListener("keydown", (e) => {
  if (e.target instanceof HTMLInputElement && e.target.type !== "range" && e.target.type !== "checkbox") return;
  if (e.code === "Space") {
    e.preventDefault();
    if (!e.repeat) estop();
    return;
  }
  if (e.repeat) return;
  if (e.code === "KeyC") send({ op: "clutch", pressed: true });
  if (e.code === "KeyM") send({ op: "mark", pressed: true });
  if (e.code === "KeyG") {
    grip = grip > 0.5 ? 0 : 1;
    $<HTMLInputElement>("grip").value = String(grip);
    send({ op: "grip", value: grip });
  }
  if (e.code in KEYS) {
    e.preventDefault();
    held.add(e.code);
  }
});
window.addEventListener("keyup", (e) => {
  if (e.code === "KeyC") send({ op: "clutch", pressed: false });
  if (e.code === "KeyM") send({ op: "mark", pressed: false });
  held.delete(e.code);
});
window.addEventListener("blur", () => held.clear());

let drag: { x: number; y: number; dx: number; dy: number; z: boolean } | null = null;
const pad = $("pad");
pad.addEventListener("pointerdown", (e) => {
  pad.setPointerCapture(e.pointerId);
  drag = { x: e.clientX, y: e.clientY, dx: 0, dy: 0, z: e.shiftKey };
});
pad.addEventListener("pointermove", (e) => {
  if (drag) { drag.dx = e.clientX - drag.x; drag.dy = e.clientY - drag.y; }
});
const endDrag = () => { drag = null; };
pad.addEventListener("pointerup", endDrag);
pad.addEventListener("pointercancel", endDrag);

let gamepadGrip = -1;
function motion(): { v: Vec3; w: Vec3 } {
  const m = [0, 0, 0, 0, 0, 0];
  for (const k of held) {
    const [axis, sign] = KEYS[k];
    m[axis] += sign * (axis < 3 ? KEY_SPEED : KEY_TURN);
  }
  if (drag) {
    const clampPad = (x: number) => Math.max(-PAD_MAX, Math.min(PAD_MAX, x * PAD_GAIN));
    if (drag.z) m[2] += clampPad(-drag.dy);
    else { m[0] += clampPad(drag.dx); m[1] += clampPad(-drag.dy); }
  }
  // The first gamepad: left stick x, y; right stick vertical z; right trigger the grip.
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  const gp = Array.from(pads).find((p) => p !== null);
  $("gamepad").textContent = gp ? `gamepad: ${gp.id}` : "no gamepad";
  if (gp) {
    const dead = (x: number) => (Math.abs(x) < 0.12 ? 0 : x);
    m[0] += dead(gp.axes[0] ?? 0) * PAD_MAX;
    m[1] += -dead(gp.axes[1] ?? 0) * PAD_MAX;
    m[2] += -dead(gp.axes[3] ?? 0) * PAD_MAX;
    const trigger = gp.buttons[7]?.value ?? 0;
    if (Math.abs(trigger - gamepadGrip) > 0.02) {
      gamepadGrip = trigger;
      send({ op: "grip", value: Math.round(trigger * 100) / 100 });
    }
  }
  const norm = Math.hypot(m[0], m[1], m[2]);
  const s = norm > 0.24 ? 0.24 / norm : 1;
  const wn = Math.hypot(m[3], m[4], m[5]);
  const sw = wn > 1.9 ? 1.9 / wn : 1;
  return { v: [m[0] * s, m[1] * s, m[2] * s], w: [m[3] * sw, m[4] * sw, m[5] * sw] };
}

let moving = false;
setInterval(() => {
  const { v, w } = motion();
  const any = v.some((x) => x !== 0) || w.some((x) => x !== 0);
  if (any || moving) send({ op: "move", v, w });
  moving = any;
}, MOVE_EVERY_MS);

setInterval(() => {
  pingId += 1;
  pingSent.set(pingId, performance.now());
  if (pingSent.size > 20) pingSent.delete(pingId - 20);
  send({ op: "ping", id: pingId });
}, 1000);

function frame() {
  scene.render();
  for (const s of jointStrips) s.draw();
  forceStrip.draw();
  rttStrip.draw();
  requestAnimationFrame(frame);
}

connect();
requestAnimationFrame(frame);
