// Scrolling strip charts on a 2D canvas: the last WINDOW_S seconds of a few series, newest at
// the right (the paper's Fig. 13 live: setpoint against measured per joint).

/** Seconds of history shown. */
export const WINDOW_S = 10;

export interface Series {
  label: string;
  color: string;
}

export class Strip {
  private readonly t: number[] = [];
  private readonly y: number[][];
  private readonly ctx: CanvasRenderingContext2D;

  constructor(
    private readonly canvas: HTMLCanvasElement,
    private readonly title: string,
    private readonly series: Series[],
    /** Shown values are multiplied by it (a unit change: m to mm, rad to deg). */
    private readonly scale = 1,
  ) {
    const ctx = canvas.getContext("2d");
    if (!ctx) throw new Error("no 2D canvas");
    this.ctx = ctx;
    this.y = series.map(() => []);
  }

  /** Adds one sample of every series at time `t` (s); a restart of time clears the history. */
  push(t: number, values: (number | null)[]) {
    if (this.t.length > 0 && t < this.t[this.t.length - 1]) this.clear();
    this.t.push(t);
    values.forEach((v, k) => this.y[k].push(v === null ? NaN : v * this.scale));
    while (this.t.length > 0 && this.t[0] < t - WINDOW_S) {
      this.t.shift();
      this.y.forEach((s) => s.shift());
    }
  }

  clear() {
    this.t.length = 0;
    this.y.forEach((s) => (s.length = 0));
  }

  draw() {
    const { canvas, ctx } = this;
    const w = (canvas.width = canvas.clientWidth * devicePixelRatio);
    const h = (canvas.height = canvas.clientHeight * devicePixelRatio);
    ctx.clearRect(0, 0, w, h);
    ctx.font = `${11 * devicePixelRatio}px sans-serif`;
    ctx.fillStyle = "#a9b1d6";
    ctx.fillText(this.title, 4 * devicePixelRatio, 12 * devicePixelRatio);
    if (this.t.length < 2) return;
    let lo = Infinity, hi = -Infinity;
    for (const s of this.y) for (const v of s) if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    if (!Number.isFinite(lo)) return;
    if (hi - lo < 1e-9) { lo -= 0.5; hi += 0.5; }
    const pad = (hi - lo) * 0.1;
    lo -= pad; hi += pad;
    const t1 = this.t[this.t.length - 1], t0 = t1 - WINDOW_S;
    const top = 16 * devicePixelRatio;
    const X = (t: number) => ((t - t0) / WINDOW_S) * w;
    const Y = (v: number) => top + (1 - (v - lo) / (hi - lo)) * (h - top - 2);
    ctx.fillText(`${hi.toPrecision(3)} .. ${lo.toPrecision(3)}`, w - 110 * devicePixelRatio, 12 * devicePixelRatio);
    this.series.forEach((s, k) => {
      ctx.strokeStyle = s.color;
      ctx.lineWidth = devicePixelRatio;
      ctx.beginPath();
      let pen = false;
      this.t.forEach((t, i) => {
        const v = this.y[k][i];
        if (!Number.isFinite(v)) { pen = false; return; }
        if (pen) ctx.lineTo(X(t), Y(v)); else ctx.moveTo(X(t), Y(v));
        pen = true;
      });
      ctx.stroke();
    });
  }
}
