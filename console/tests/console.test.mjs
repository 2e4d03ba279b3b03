// The console in a real browser: Debian's Chromium, headless, driven by playwright-core, against
// a real `fulcrum console` process on loopback. FULCRUM_BIN names the binary (default: the
// workspace's target/debug/fulcrum), CHROMIUM the browser (default /usr/bin/chromium).

import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { spawn, execFileSync } from "node:child_process";
import os from "node:os";
import { createInterface } from "node:readline";
import { fileURLToPath } from "node:url";
import path from "node:path";
import fs from "node:fs";
import { chromium } from "playwright-core";

const here = path.dirname(fileURLToPath(import.meta.url));
const root = path.resolve(here, "../..");
const bin = process.env.FULCRUM_BIN ?? path.join(root, "target/debug/fulcrum");
const web = path.join(root, "console/dist");
const shots = path.join(root, "target/console-test");

/** Starts `fulcrum console` and resolves with the process and its address line. */
function startConsole(args = []) {
  const child = spawn(bin, ["console", "--json", "--web", web, "--duration", "300", ...args], {
    stdio: ["ignore", "pipe", "inherit"],
  });
  return new Promise((resolve, reject) => {
    const lines = createInterface({ input: child.stdout });
    lines.once("line", (line) => resolve({ child, ...JSON.parse(line) }));
    child.once("exit", (code) => reject(new Error(`fulcrum console exited with ${code}`)));
  });
}

function stop(c) {
  return new Promise((resolve) => {
    if (c.child.exitCode !== null) return resolve();
    c.child.once("exit", resolve);
    c.child.kill("SIGTERM");
  });
}

let browser;
before(async () => {
  fs.mkdirSync(shots, { recursive: true });
  browser = await chromium.launch({
    executablePath: process.env.CHROMIUM ?? "/usr/bin/chromium",
    args: ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-background-networking"],
  });
});
after(async () => {
  await browser?.close();
});

/** Waits until the page's last state frame satisfies `ok` (a function of it, run in the page). */
async function until(page, ok, what, timeout = 20000) {
  try {
    await page.waitForFunction(ok, null, { timeout, polling: 50 });
  } catch (e) {
    const last = await page.evaluate(() => window.fulcrum.last && { state: window.fulcrum.last.state, homed: window.fulcrum.last.homed, engaged: window.fulcrum.last.engaged, powered: window.fulcrum.last.powered });
    throw new Error(`${what}: not within ${timeout} ms; last state ${JSON.stringify(last)}`);
  }
}

/** Distinct colours in a PNG, counted in the page from the screenshot itself. */
async function colours(page, png) {
  return page.evaluate(async (b64) => {
    const img = new Image();
    img.src = `data:image/png;base64,${b64}`;
    await img.decode();
    const c = document.createElement("canvas");
    c.width = img.width;
    c.height = img.height;
    const ctx = c.getContext("2d");
    ctx.drawImage(img, 0, 0);
    const d = ctx.getImageData(0, 0, c.width, c.height).data;
    const seen = new Set();
    for (let i = 0; i < d.length; i += 4 * 7) seen.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]);
    return seen.size;
  }, png.toString("base64"));
}

const tip = (page) => page.evaluate(() => window.fulcrum.last.tip);

/** Enables, homes and engages by the page's own buttons; the engagement is waited for by the caller. */
async function enableHomeEngage(page) {
  await page.click("#enable");
  await until(page, () => window.fulcrum.last.state === "ENABLED", "enabled");
  await page.click("#home");
  await until(page, () => window.fulcrum.last.homed && !window.fulcrum.last.busy, "homed");
  await page.click("#engage");
}
const distance = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);

test("the page loads, renders the slave, and drives it through its own buttons and keys", async () => {
  const c = await startConsole(["--port", "0"]);
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  // A gamepad for the Gamepad API, its sticks set by the test (headless Chromium has none).
  await page.addInitScript(() => {
    window.testPad = { id: "test pad (standard mapping)", axes: [0, 0, 0, 0], buttons: Array.from({ length: 17 }, () => ({ value: 0, pressed: false })) };
    navigator.getGamepads = () => [window.testPad];
  });
  try {
    await page.goto(c.url);
    await until(page, () => window.fulcrum.hello && window.fulcrum.last, "the first state");
    assert.equal(await page.textContent("#role"), "operator");
    // The 3D view renders: its screenshot is a picture, not one colour.
    await page.waitForTimeout(500);
    const shot = await page.locator("#view").screenshot({ path: path.join(shots, "view.png") });
    const n = await colours(page, shot);
    assert.ok(n > 50, `the 3D view has ${n} colours: blank`);
    // Enable, home, engage, through the page's own buttons.
    await enableHomeEngage(page);
    await until(page, () => window.fulcrum.last.engaged, "engaged");
    // A held key moves the hand, and the slave follows it.
    const before = await tip(page);
    await page.keyboard.down("ArrowRight");
    await page.waitForTimeout(1200);
    await page.keyboard.up("ArrowRight");
    await page.waitForTimeout(500);
    const after = await tip(page);
    assert.ok(distance(before, after) > 2e-3, `the tip moved ${distance(before, after)} m under the key`);
    // A drag on the pad moves it too.
    const pad = await page.locator("#pad").boundingBox();
    await page.mouse.move(pad.x + pad.width / 2, pad.y + pad.height / 2);
    await page.mouse.down();
    await page.mouse.move(pad.x + pad.width / 2, pad.y + pad.height / 2 - 60, { steps: 5 });
    await page.waitForTimeout(1000);
    await page.mouse.up();
    await page.waitForTimeout(500);
    const dragged = await tip(page);
    assert.ok(distance(after, dragged) > 2e-3, `the tip moved ${distance(after, dragged)} m under the drag`);
    // The gamepad's left stick moves it too, and the page names the pad.
    assert.match(await page.textContent("#gamepad"), /test pad/);
    await page.evaluate(() => (window.testPad.axes[0] = 0.8));
    await page.waitForTimeout(1000);
    await page.evaluate(() => (window.testPad.axes[0] = 0));
    await page.waitForTimeout(500);
    const padded = await tip(page);
    assert.ok(distance(dragged, padded) > 2e-3, `the tip moved ${distance(dragged, padded)} m under the gamepad`);
    await page.screenshot({ path: path.join(shots, "console.png") });
    // The emergency stop (Space): the slave is stopped and unpowered, and the page says so.
    await page.keyboard.press("Space");
    await until(page, () => window.fulcrum.last.state === "FAULT" && !window.fulcrum.last.powered, "stopped");
    const stopRecord = await page.evaluate(() => window.fulcrum.last.stop);
    assert.ok(stopRecord.cycles_after_arrival <= 1, JSON.stringify(stopRecord));
    assert.equal(await page.textContent("#state"), "FAULT");
    assert.match(await page.textContent("#events"), /SAFETY emergency_stop/);
    const still = await tip(page);
    await page.keyboard.down("ArrowLeft");
    await page.waitForTimeout(800);
    await page.keyboard.up("ArrowLeft");
    assert.ok(distance(still, await tip(page)) < 1e-3, "the stopped slave moved");
  } finally {
    await page.close();
    await stop(c);
  }
});

test("the page reconnects by itself after the console restarts, and a dropped operator pauses the slave", async () => {
  let c = await startConsole(["--port", "0"]);
  const port = c.port;
  const page = await browser.newPage();
  const observer = await browser.newPage();
  try {
    await page.goto(c.url);
    await until(page, () => window.fulcrum.last, "the first state");
    await observer.goto(c.url);
    await until(observer, () => window.fulcrum.last, "the observer's first state");
    assert.equal(await observer.textContent("#role"), "observer");
    assert.ok(await observer.isDisabled("#enable"), "an observer's buttons are off");
    await page.click("#enable");
    await until(observer, () => window.fulcrum.last.state === "ENABLED", "enabled");
    // The operator's page goes: the slave pauses, as on a link loss.
    await page.close();
    await until(observer, () => window.fulcrum.last.state === "PAUSED", "paused after the operator left");
    // The console restarts on the same port: the page finds it again by itself.
    await stop(c);
    await until(observer, () => !window.fulcrum.connected, "the page saw the console go");
    c = await startConsole(["--port", String(port)]);
    await until(observer, () => window.fulcrum.connected && window.fulcrum.reconnects >= 1 && window.fulcrum.last.session === 1 && window.fulcrum.last.state === "DISABLED", "reconnected");
    assert.match(await observer.textContent("#connection"), /reconnected/);
    // Back as the first page of the new console: the operator.
    assert.equal(await observer.textContent("#role"), "operator");
  } finally {
    await observer.close();
    await stop(c);
  }
});

test("bound beyond loopback, the page asks for the token and nothing is served without it", async () => {
  const c = await startConsole(["--port", "0", "--bind", "0.0.0.0"]);
  assert.ok(c.token, "a token is printed");
  const context = await browser.newContext();
  const page = await context.newPage();
  try {
    const bare = `http://127.0.0.1:${c.port}/`;
    const r = await page.goto(bare);
    assert.equal(r.status(), 401);
    assert.match(await page.textContent("body"), /access token/);
    assert.equal(await page.evaluate(() => typeof window.fulcrum), "undefined");
    // A wrong token: refused again.
    await page.fill("#token", "0123456789abcdef0123456789abcdef");
    await Promise.all([page.waitForNavigation(), page.click("#login")]);
    assert.match(await page.textContent("body"), /access token/);
    // Without the cookie, the WebSocket is refused too.
    const opened = await page.evaluate((port) => new Promise((resolve) => {
      const ws = new WebSocket(`ws://127.0.0.1:${port}/ws`);
      ws.onopen = () => resolve(true);
      ws.onerror = () => resolve(false);
    }), c.port);
    assert.equal(opened, false);
    // The right one opens the console.
    await page.fill("#token", c.token);
    await Promise.all([page.waitForNavigation(), page.click("#login")]);
    await until(page, () => window.fulcrum && window.fulcrum.last, "the console behind the token");
    assert.equal(await page.textContent("#role"), "operator");
  } finally {
    await context.close();
    await stop(c);
  }
});

test("a run's log plays back, and the timeline scrubs it with the 3D view and plots following", async () => {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), "fulcrum-replay-"));
  execFileSync(bin, ["sim", "--duration", "6", "--out", dir], { stdio: "ignore" });
  const c = await startConsole(["--port", "0", "--replay", path.join(dir, "run.mcap")]);
  const page = await browser.newPage();
  try {
    await page.goto(c.url);
    await until(page, () => window.fulcrum.hello && window.fulcrum.last && window.fulcrum.last.playing !== null, "the replay's first frame");
    const replay = await page.evaluate(() => window.fulcrum.hello.replay);
    assert.equal(replay.file, "run.mcap");
    assert.ok(replay.end_s > 5, JSON.stringify(replay));
    assert.ok(await page.isVisible("#timeline"));
    assert.ok(await page.isHidden("#controls"), "a replay has no workstation buttons");
    const seek = (t) =>
      page.locator("#timeline").evaluate((el, t) => {
        el.value = String(t);
        el.dispatchEvent(new Event("input"));
      }, t);
    // Hold it (it may have played to its end already), then scrub to the start and to the end:
    // the slave is where the log had it.
    if (await page.evaluate(() => window.fulcrum.last.playing)) await page.click("#play");
    await until(page, () => window.fulcrum.last.playing === false, "held");
    await seek(replay.start_s);
    await until(page, () => Math.abs(window.fulcrum.last.t - window.fulcrum.hello.replay.start_s) < 0.05, "scrubbed to the start");
    const first = await tip(page);
    await seek(replay.end_s);
    await until(page, () => Math.abs(window.fulcrum.last.t - window.fulcrum.hello.replay.end_s) < 0.05, "scrubbed to the end");
    const last = await tip(page);
    assert.ok(distance(first, last) > 1e-3, `the tip moved ${distance(first, last)} m between the log's ends`);
    assert.match(await page.textContent("#replay-time"), /s$/);
    await page.screenshot({ path: path.join(shots, "replay.png") });
  } finally {
    await page.close();
    await stop(c);
    fs.rmSync(dir, { recursive: true, force: true });
  }
});

test("a setup's log plays back one arm with the other arm drawn beside it", async () => {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), "fulcrum-replay-setup-"));
  execFileSync(bin, ["sim", "--setup", "bimanual", "--scenario", "bimanual-suturing", "--duration", "3", "--out", dir], { stdio: "ignore" });
  const c = await startConsole(["--port", "0", "--replay", path.join(dir, "run.mcap"), "--arm", "arm2"]);
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  try {
    await page.goto(c.url);
    await until(page, () => window.fulcrum.last && window.fulcrum.otherArms === 1, "the other arm drawn");
    assert.equal(await page.evaluate(() => window.fulcrum.hello.replay.file), "run.mcap (arm2)");
    const other = await page.evaluate(() => window.fulcrum.last.others[0]);
    assert.equal(other.name, "arm1");
    // The other arm's instrument is in this arm's frame: its shaft passes its own port, 200 mm
    // across the patient from this arm's fulcrum (the setup's ports at x = -100 and +100 mm).
    const [a, b] = other.bodies.shaft;
    assert.ok(a.concat(b).every(Number.isFinite), JSON.stringify(other));
    const mine = await page.evaluate(() => window.fulcrum.last.bodies.shaft);
    assert.ok(distance(a, mine[0]) > 0.05, `the two shafts' bases are ${distance(a, mine[0])} m apart`);
    await page.screenshot({ path: path.join(shots, "replay-setup.png") });
  } finally {
    await page.close();
    await stop(c);
    fs.rmSync(dir, { recursive: true, force: true });
  }
});

test("under the supervisory mode the 3D view shows the predicted tip ahead of the confirmed one", async () => {
  // A 600 ms round trip on the in-process link: the prediction runs ahead of what is confirmed.
  const c = await startConsole(["--port", "0", "--architecture", "supervisory", "--round-trip-ms", "600"]);
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  try {
    await page.goto(c.url);
    await until(page, () => window.fulcrum.hello && window.fulcrum.last, "the first state");
    assert.equal(await page.evaluate(() => window.fulcrum.last.prediction), null, "no prediction before engaging");
    assert.ok(await page.locator("#prediction").isHidden());
    await enableHomeEngage(page);
    await until(page, () => window.fulcrum.last.engaged && window.fulcrum.last.prediction !== null && window.fulcrum.predicting, "predicting");
    // While the hand moves, the predicted tip leads the confirmed one by the motion of a round
    // trip; after it stops, the slave catches up and the two meet.
    await page.keyboard.down("ArrowRight");
    await page.waitForTimeout(1000);
    const moving = await page.evaluate(() => window.fulcrum.last.prediction);
    await page.keyboard.up("ArrowRight");
    const gap = (p) => distance(p.predicted_tip, p.confirmed_tip);
    assert.ok(gap(moving) > 1e-3, `the prediction leads by ${gap(moving)} m while the hand moves`);
    assert.match(await page.textContent("#prediction"), /mm ahead of the confirmed/);
    await page.screenshot({ path: path.join(shots, "supervisory.png") });
    await until(page, () => {
      const p = window.fulcrum.last.prediction;
      return p && Math.hypot(...p.predicted_tip.map((x, k) => x - p.confirmed_tip[k])) < 3e-4;
    }, "the confirmed tip reaches the predicted one");
    // The confirmed tip is where the slave's tool is.
    const last = await page.evaluate(() => window.fulcrum.last);
    assert.ok(distance(last.prediction.confirmed_tip, last.tip) < 1e-3, JSON.stringify(last.prediction));
  } finally {
    await page.close();
    await stop(c);
  }
});

test("with marked goals the mark button, not the clock, sends the supervisory mode's next goal", async () => {
  // The built-in robot with `supervisory_goals = "marked"`.
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), "fulcrum-console-marked-"));
  const robot = path.join(dir, "marked.toml");
  const built = fs.readFileSync(path.join(here, "..", "..", "robots", "berkeley-ucsf-1999.toml"), "utf8");
  assert.match(built, /^supervisory_goals = "periodic"/m);
  fs.writeFileSync(robot, built.replace(/^supervisory_goals = "periodic"/m, 'supervisory_goals = "marked"'));
  const c = await startConsole(["--port", "0", "--robot", robot, "--architecture", "supervisory"]);
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  try {
    await page.goto(c.url);
    await until(page, () => window.fulcrum.hello && window.fulcrum.last, "the first state");
    await enableHomeEngage(page);
    await until(page, () => window.fulcrum.last.prediction !== null && window.fulcrum.last.prediction.goals === 1, "the goal of the press");
    // The hand moves; no goal follows it until the mark.
    await page.keyboard.down("ArrowRight");
    await page.waitForTimeout(600);
    await page.keyboard.up("ArrowRight");
    await page.waitForTimeout(300);
    let p = await page.evaluate(() => window.fulcrum.last);
    assert.equal(p.prediction.goals, 1, "no goal without a mark");
    assert.ok(distance(p.tip, p.prediction.confirmed_tip) < 1e-3);
    const before = p.tip;
    // M held for a while marks one goal; the tool goes there.
    await page.keyboard.down("KeyM");
    await page.waitForTimeout(300);
    await page.keyboard.up("KeyM");
    await until(page, () => window.fulcrum.last.prediction.goals === 2, "the marked goal");
    await until(page, () => {
      const s = window.fulcrum.last;
      return Math.hypot(...s.tip.map((x, k) => x - s.prediction.predicted_tip[k])) < 3e-4;
    }, "the tool at the marked goal");
    p = await page.evaluate(() => window.fulcrum.last);
    assert.equal(p.prediction.goals, 2, "a held button marks once");
    assert.ok(distance(p.tip, before) > 2e-3, `the tool moved ${distance(p.tip, before)} m to the mark`);
    assert.match(await page.textContent("#prediction"), /2 goals sent/);
    // The button does what the key does.
    await page.locator("#mark").click();
    await until(page, () => window.fulcrum.last.prediction.goals === 3, "the button's goal");
  } finally {
    await page.close();
    await stop(c);
    fs.rmSync(dir, { recursive: true, force: true });
  }
});

test("pressing the tool into the tissue lights the tactile display", async () => {
  const c = await startConsole(["--port", "0"]);
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  try {
    await page.goto(c.url);
    await until(page, () => window.fulcrum.hello && window.fulcrum.last, "the first state");
    assert.equal(await page.textContent("#tactile-peak"), "no contact");
    await enableHomeEngage(page);
    await until(page, () => window.fulcrum.last.engaged, "engaged");
    // Into the tissue (the master's y maps to F's z, into the body) until it pushes back.
    await page.keyboard.down("ArrowUp");
    try {
      await until(page, () => Math.hypot(...window.fulcrum.last.contact_force) > 0.1, "in contact", 30000);
    } finally {
      await page.keyboard.up("ArrowUp");
    }
    await until(page, () => window.fulcrum.tactilePeakKpa > 1, "the display lit");
    assert.match(await page.textContent("#tactile-peak"), /peak [\d.]+ kPa/);
    const shot = await page.locator("#tactile").screenshot({ path: path.join(shots, "tactile.png") });
    assert.ok((await colours(page, shot)) > 1, "the display is one colour");
    // The display is the array the feedback carried, read while the tool is in contact.
    const { tactile, contact_force } = await page.evaluate(() => window.fulcrum.last);
    assert.equal(tactile.length, 16);
    assert.ok(tactile.some((p) => p > 0), JSON.stringify(tactile));
    assert.ok(Math.hypot(...contact_force) > 0, "still in contact");
  } finally {
    await page.close();
    await stop(c);
  }
});
