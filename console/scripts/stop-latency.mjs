// Measures the console's emergency stop: presses it N times (a restart and an enable before
// each), and prints how long each took from its arrival at the console to the servo cycle that
// cut the power, as the console's own frames report it (`stop.latency_ms`,
// `stop.cycles_after_arrival`).
//
//   fulcrum console --port 8080 &
//   node --experimental-websocket console/scripts/stop-latency.mjs ws://127.0.0.1:8080/ws 20
//
// (Node 22 and later have WebSocket without the flag.)

const url = process.argv[2] ?? "ws://127.0.0.1:8080/ws";
const presses = Number(process.argv[3] ?? 20);
const wait = (ms) => new Promise((r) => setTimeout(r, ms));
const ws = new WebSocket(url);
let last = null;
ws.onmessage = (e) => {
  const m = JSON.parse(e.data);
  if (m.type === "hello" && m.role !== "operator") {
    console.error("another page is the operator: close it first");
    process.exit(1);
  }
  if (m.type === "state") last = m;
};
await new Promise((resolve, reject) => {
  ws.onopen = resolve;
  ws.onerror = () => reject(new Error(`cannot open ${url}`));
});
const latency = [];
const cycles = [];
for (let i = 0; i < presses; i++) {
  ws.send(JSON.stringify({ op: "restart" }));
  await wait(150);
  ws.send(JSON.stringify({ op: "enable" }));
  await wait(200);
  ws.send(JSON.stringify({ op: "stop" }));
  await wait(150);
  if (!last || last.state !== "FAULT" || last.powered || !last.stop) throw new Error(`press ${i + 1}: not stopped (${last?.state})`);
  latency.push(last.stop.latency_ms);
  cycles.push(last.stop.cycles_after_arrival);
}
latency.sort((a, b) => a - b);
const q = (p) => latency[Math.min(latency.length - 1, Math.floor(p * latency.length))];
console.log(JSON.stringify({ presses, latency_ms: { min: latency[0], median: q(0.5), max: latency[latency.length - 1] }, cycles_after_arrival_max: Math.max(...cycles) }));
ws.close();
process.exit(0);
