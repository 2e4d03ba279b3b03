// The console's WebSocket protocol, as the server (crates/fulcrum-cli/src/console) speaks it:
// docs/console.md gives every field.

export type Vec3 = [number, number, number];

export interface Pose {
  p: Vec3;
  /** Rotation, row-major. */
  r: number[];
}

export interface Hello {
  type: "hello";
  role: "operator" | "observer";
  robot: string;
  period_s: number;
  joints: string[];
  joint_limits: [number, number][];
  workspace: {
    tip_distance: [number, number];
    cone_half_angle_deg: number;
    forbidden: [string, Vec3, number][];
  };
  tissue: {
    surface_point: Vec3;
    surface_normal: Vec3;
    inclusion_centre: Vec3;
    inclusion_radius: number;
  } | null;
  r_fm: number[];
  handle_home: Pose;
  hand_reach: number;
  scale_range: [number, number];
  replay: { file: string; scenario: string | null; start_s: number; end_s: number } | null;
}

export interface SafetyEvent {
  time_s: number;
  check: string;
  what: string;
  value: number;
  limit: number;
  response: string;
}

export interface WorkstationEvent {
  time_s: number;
  cycle: number;
  event: string;
  [key: string]: unknown;
}

export interface StateFrame {
  type: "state";
  t: number;
  cycle: number;
  session: number;
  state: "DISABLED" | "ENABLED" | "PAUSED" | "FAULT";
  homed: boolean;
  busy: boolean;
  engaged: boolean;
  powered: boolean;
  clutch: boolean;
  engage: boolean;
  grip: number;
  scale: number;
  setpoint: number[];
  measured: number[];
  tip: Vec3;
  setpoint_tip: Vec3;
  bodies: Bodies;
  tool: Pose;
  handle: Pose;
  hand: Pose;
  hand_force: Vec3;
  contact_force: Vec3;
  link_rtt_ms: number | null;
  events: WorkstationEvent[];
  safety: SafetyEvent[];
  notes: string[];
  stop: { cycle: number; cycles_after_arrival: number; latency_ms: number } | null;
  stats: { accepted: number; malformed: number; oversized: number; refused: number };
  clients: number;
  /** A replay: whether it plays; null when live. */
  playing: boolean | null;
  /** A setup's replay: the other arms, in this arm's fulcrum frame. */
  others: { name: string; bodies: Bodies }[];
  /** The supervisory mode: the tip the console predicts and the tip the slave confirmed (F, m). */
  prediction: { predicted_tip: Vec3; confirmed_tip: Vec3; goals: number | null } | null;
  /** The tactile display: the array at the jaws' tip, 4 x 4, row by row (Pa). */
  tactile: number[];
}

export interface Bodies {
  shaft: [Vec3, Vec3];
  jaws: [Vec3, Vec3];
  arm: [Vec3, Vec3];
  legs: [[Vec3, Vec3], [Vec3, Vec3]];
}

export interface History {
  type: "history";
  t: number[];
  setpoint: number[][];
  measured: number[][];
}

export type ServerMessage =
  | Hello
  | StateFrame
  | History
  | { type: "pong"; id: number }
  | { type: "error" | "refused"; message: string };

export type Request =
  | { op: "enable" | "disable" | "home" | "pause" | "resume" | "engage" | "disengage" | "stop" | "restart" }
  | { op: "clutch"; pressed: boolean }
  | { op: "mark"; pressed: boolean }
  | { op: "move"; v: Vec3; w: Vec3 }
  | { op: "grip"; value: number }
  | { op: "scale"; value: number }
  | { op: "seek"; t: number }
  | { op: "play"; playing: boolean }
  | { op: "ping"; id: number };
