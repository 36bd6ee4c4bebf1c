// browser.test.mjs - the cvrd web page in Debian's chromium (playwright-core).
//
// Starts cvrd on a free 127.0.0.1 port with a private --shm-prefix and the
// source tree's web/ directory, creates a generated grid, then drives the page:
// first image, orbit drag, TF edit, a bad request's server message, follow
// mode picking up `cvr stream`, a grid of several blocks (listed, rendered as
// the one-block grid is), and the token flow (a second daemon with
// --token-file).  Screenshots go to $CVR_BROWSER_OUT (the build directory).
// Env: CVRD, CVR (binaries), CVR_SOURCE_ROOT, CVR_BROWSER_OUT.
import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { spawn, execFile } from "node:child_process";
import { createServer } from "node:net";
import { createHash } from "node:crypto";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import { chromium } from "playwright-core";

const CVRD = process.env.CVRD, CVR = process.env.CVR;
const SRC = process.env.CVR_SOURCE_ROOT || path.resolve(import.meta.dirname, "../..");
const OUT = process.env.CVR_BROWSER_OUT || fs.mkdtempSync(path.join(os.tmpdir(), "cvr-browser-"));
const SHM_PREFIX = `/cvrt-br${process.pid}-`;
const GRID = "bt";
const daemons = [];
let browser, context, page, base;

function freePort() {
  return new Promise((resolve, reject) => {
    const s = createServer();
    s.once("error", reject);
    s.listen(0, "127.0.0.1", () => { const p = s.address().port; s.close(() => resolve(p)); });
  });
}

async function startDaemon(extra = []) {
  assert.ok(CVRD, "CVRD (path of cvrd) must be set");
  const port = await freePort();
  const url = `http://127.0.0.1:${port}`;
  const log = fs.openSync(path.join(OUT, `cvrd-${port}.log`), "w");
  const child = spawn(CVRD, ["serve", "--listen", `127.0.0.1:${port}`, "--web-dir", path.join(SRC, "web"),
                             "--shm-prefix", SHM_PREFIX + port + "-", ...extra],
                      { stdio: ["ignore", log, log] });
  const d = { child, url, exited: null };
  child.on("exit", (code, sig) => { d.exited = `exit ${code} ${sig || ""}`; });
  daemons.push(d);
  for (let i = 0; i < 100; i++) {
    if (d.exited) throw new Error(`cvrd serve died at start (${d.exited}); see ${OUT}/cvrd-${port}.log`);
    try { if ((await fetch(url + "/healthz")).ok) return d; } catch { /* not up yet */ }
    await new Promise((r) => setTimeout(r, 100));
  }
  throw new Error(`cvrd did not answer /healthz on ${url} within 10 s`);
}

async function createGrid(url, headers = {}) {
  const r = await fetch(url + "/v1/grids", {
    method: "POST", headers: { "Content-Type": "application/json", ...headers },
    body: JSON.stringify({ id: GRID, generator: { name: "warped_box", dims: [24, 20, 16] } }),
  });
  assert.equal(r.status, 201, `POST /v1/grids: ${r.status} ${await r.text()}`);
}

function run(cmd, args) {
  return new Promise((resolve) => {
    execFile(cmd, args, { timeout: 60000 }, (err, stdout, stderr) =>
      resolve({ code: err ? (err.code ?? 1) : 0, stdout, stderr }));
  });
}

// What the page shows now: seq, generation, resolution, PNG hash, opaque fraction.
async function shown() {
  return page.evaluate(async () => {
    const s = window.cvr.state;
    if (!s.imageBlob) return { seq: s.seq };
    const buf = await s.imageBlob.arrayBuffer();
    const digest = Array.from(new Uint8Array(await crypto.subtle.digest("SHA-256", buf)))
      .map((b) => b.toString(16).padStart(2, "0")).join("");
    const bmp = await createImageBitmap(s.imageBlob);
    const cv = new OffscreenCanvas(bmp.width, bmp.height);
    const cx = cv.getContext("2d");
    cx.drawImage(bmp, 0, 0);
    const px = cx.getImageData(0, 0, bmp.width, bmp.height).data;
    let opaque = 0;
    for (let i = 3; i < px.length; i += 4) if (px[i] > 8) opaque++;
    return { seq: s.seq, generation: s.shownGeneration, res: s.shownRes, hash: digest,
             width: bmp.width, height: bmp.height, opaque: opaque / (bmp.width * bmp.height),
             camera: s.shownCamera, lowSeen: s.lowSeen || 0 };
  });
}

// Wait until a full-resolution image newer than seq is on screen and no render is pending.
async function settledAfter(seq, timeout = 20000) {
  await page.waitForFunction((q) => {
    const s = window.cvr.state;
    return s.seq > q && s.shownRes === "full" && !s.inflight && !s.want;
  }, seq, { timeout });
  return shown();
}

async function shot(name) { await page.screenshot({ path: path.join(OUT, `${name}.png`) }); }

before(async () => {
  const d = await startDaemon();
  base = d.url;
  await createGrid(base);
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), "cvr-chromium-"));
  context = await chromium.launchPersistentContext(profile, {
    executablePath: "/usr/bin/chromium", headless: true,
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync"],
    viewport: { width: 1000, height: 640 },
  });
  browser = context;
  page = context.pages()[0] || await context.newPage();
  page.on("pageerror", (e) => { console.error("page error:", e.message); pageErrors.push(e.message); });
  // Nothing may be fetched from anywhere but the daemon.
  await context.route("**/*", (route) => {
    const u = route.request().url();
    if (u.endsWith("/v1/presets")) presetFetches++;
    if (u.startsWith(base) || u.startsWith("blob:") || u.startsWith("data:") || daemons.some((x) => u.startsWith(x.url)))
      return route.continue();
    foreign.push(u);
    return route.abort();
  });
});
const pageErrors = [], foreign = [];
let presetFetches = 0;

after(async () => {
  if (browser) await browser.close().catch(() => {});
  for (const d of daemons) {
    await fetch(d.url + `/v1/grids/${GRID}`, { method: "DELETE", headers: d.headers || {} }).catch(() => {});
    d.child.kill("SIGTERM");
  }
  await new Promise((r) => setTimeout(r, 300));
  for (const f of fs.readdirSync("/dev/shm"))   // segments of our private prefix only
    if (("/" + f).startsWith(SHM_PREFIX)) fs.rmSync(path.join("/dev/shm", f), { force: true });
});

test("the page loads and shows a rendered image of the grid", async () => {
  await page.goto(`${base}/#grid=${GRID}&field=scalar`);
  const s = await settledAfter(0);
  const view = await page.evaluate(() => [document.getElementById("view").clientWidth,
                                          document.getElementById("view").clientHeight]);
  assert.deepEqual([s.width, s.height], view, "the image is rendered at the view's size");
  assert.ok(s.opaque > 0.02, `the image shows the grid (opaque fraction ${s.opaque})`);
  assert.ok(s.generation >= 1, "X-Cvr-Generation shown");
  assert.match(await page.textContent("#s-render"), /ms/, "render time from the headers is shown");
  assert.match(await page.textContent("#s-traversal"), /ms/);
  assert.equal(await page.inputValue("#grid"), GRID);
  assert.equal(await page.inputValue("#field"), "scalar");
  // The colour presets are the daemon's: menu and colour bar from GET /v1/presets.
  const pr = (await (await fetch(`${base}/v1/presets`)).json()).presets;
  assert.ok(pr.length >= 6, "the daemon lists its presets");
  assert.ok(presetFetches >= 1, "the page fetched GET /v1/presets");
  assert.deepEqual(await page.$$eval("#preset option", (os) => os.map((o) => o.value)),
                   pr.map((p) => p.name), "the preset menu is the daemon's list, in its order");
  const bar = await page.evaluate(() => window.cvr.editor.colours);
  const first = pr[0];   // the menu starts on the first preset
  // The bar is drawn from the renderer's colours ("colors": its compiled pieces,
  // linear in RGB between points), not from RGBPoints interpolated in RGB: for a
  // Diverging preset (Cool to Warm) the two differ visibly.
  assert.equal(first.color_space, "Diverging", "the first preset is a Diverging one");
  assert.ok(first.colors.length > first.rgb_points.length, "the colour space adds points");
  assert.equal(bar.length, first.colors.length / 4, "the colour bar has the renderer's points");
  assert.deepEqual(bar[bar.length - 1].slice(1), first.colors.slice(-3), "and its colours");
  const lerp = (pts, s) => {   // [s, r, g, b, ...] interpolated linearly at s
    let i = 0;
    while (i < pts.length / 4 - 2 && pts[4 * (i + 1)] <= s) i++;
    const s0 = pts[4 * i], s1 = pts[4 * i + 4], t = s1 > s0 ? (s - s0) / (s1 - s0) : 0;
    return [1, 2, 3].map((c) => pts[4 * i + c] + t * (pts[4 * i + 4 + c] - pts[4 * i + c]));
  };
  const flat = bar.flat();   // the page's stops, s normalised to 0..1 as the preset's own range is
  let worstBar = 0, worstRgb = 0;
  for (let k = 0; k <= 100; k++) {
    const s = k / 100, want = lerp(first.colors, s), got = lerp(flat, s), naive = lerp(first.rgb_points, s);
    for (let c = 0; c < 3; c++) {
      worstBar = Math.max(worstBar, Math.abs(got[c] - want[c]));
      worstRgb = Math.max(worstRgb, Math.abs(naive[c] - want[c]));
    }
  }
  assert.ok(worstBar < 1e-6, `the bar's colours are the renderer's (off by ${worstBar})`);
  assert.ok(worstRgb > 10 / 255, `RGBPoints in RGB would differ visibly (${(255 * worstRgb).toFixed(1)}/255)`);
  // The pixels drawn: the bar's middle column is the renderer's colour there.
  const mid = await page.evaluate(() => {
    const ed = window.cvr.editor, a = ed.area(), c = ed.canvas, h = c.height;
    const x = Math.floor((a.x0 + a.x1) / 2), px = ed.ctx.getImageData(x, h - 13, 1, 1).data;   // inside the bar (tfedit.js: PAD 8, BAR 10)
    return { u: (x - a.x0) / (a.x1 - a.x0), rgb: [px[0], px[1], px[2]] };
  });
  const wantMid = lerp(first.colors, mid.u).map((v) => Math.round(v * 255));
  for (let c = 0; c < 3; c++)
    assert.ok(Math.abs(mid.rgb[c] - wantMid[c]) <= 1, `bar pixel ${mid.rgb} vs the renderer's ${wantMid}`);
  // The page's first camera is VTK's ResetCamera on the bounds, as the daemon's
  // default: the same request without a camera must give the same image.
  const body = await page.evaluate(() => window.cvr.state.lastBody);
  delete body.camera;
  const r = await fetch(`${base}/v1/grids/${GRID}/render`, {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
  assert.equal(r.status, 200);
  const hash = createHash("sha256").update(Buffer.from(await r.arrayBuffer())).digest("hex");
  assert.equal(hash, s.hash, "page camera == daemon default camera (same PNG)");
  await shot("01-loaded");
});

test("a drag orbits the camera: low-resolution images while moving, then a new full image", async () => {
  const before = await settledAfter(0);
  const box = await page.locator("#view").boundingBox();
  const x = box.x + box.width / 2, y = box.y + box.height / 2;
  await page.mouse.move(x, y);
  await page.mouse.down();
  // Coalescing, without assuming how fast renders come back: 12 moves in one
  // task (no render can complete in between) send at most one request; the
  // others leave one pending low-resolution render, sent when that returns.
  const burst = await page.evaluate(([x0, y0]) => {
    const st = window.cvr.state, view = document.getElementById("view"), r0 = st.requests;
    for (let i = 1; i <= 12; i++)
      view.dispatchEvent(new PointerEvent("pointermove", { clientX: x0 - i * 3, clientY: y0 - i, bubbles: true }));
    return { sent: st.requests - r0, want: st.want, inflight: st.inflight };
  }, [x, y]);
  assert.ok(burst.sent <= 1 && burst.inflight && burst.want === "low",
            `12 moves in one go: ${burst.sent} requests sent, pending ${burst.want} (moves coalesce instead of queueing)`);
  for (let i = 1; i <= 12; i++) {
    await page.mouse.move(x + i * 12, y + i * 4);
    await page.waitForTimeout(30);
  }
  await page.mouse.up();
  const s = await settledAfter(before.seq);
  assert.notDeepEqual(s.camera.position, before.camera.position, "camera position changed");
  assert.ok(s.lowSeen > before.lowSeen, "a reduced-resolution image arrived during the drag");
  assert.notEqual(s.hash, before.hash, "the new image differs");
  const st = await page.evaluate(() => ({ max: window.cvr.state.maxInflight }));
  assert.equal(st.max, 1, "never more than one render request in flight");
  await shot("02-orbited");
});

test("the Shade toggle asks for gradient shading and gives a different image", async () => {
  const before = await settledAfter(0);
  await page.check("#shade");
  const s = await settledAfter(before.seq);
  const body = await page.evaluate(() => window.cvr.state.lastBody);
  assert.equal(body.shading, true, "the request asks for shading");
  assert.notEqual(s.hash, before.hash, "the shaded image differs");
  await page.uncheck("#shade");
  const back = await settledAfter(s.seq);
  assert.equal((await page.evaluate(() => window.cvr.state.lastBody)).shading, false, "and off again");
  assert.equal(back.hash, before.hash, "unshaded again: the same image as before");
});

test("the Wall choice asks for an opaque boundary face and gives a different image", async () => {
  const before = await settledAfter(0);
  await page.selectOption("#wall", "kmin");
  const s = await settledAfter(before.seq);
  const body = await page.evaluate(() => window.cvr.state.lastBody);
  assert.deepEqual(body.surfaces, [{ face: "kmin" }], "the request names the face");
  assert.notEqual(s.hash, before.hash, "the image with the wall differs");
  await page.selectOption("#wall", "");
  const back = await settledAfter(s.seq);
  assert.equal((await page.evaluate(() => window.cvr.state.lastBody)).surfaces, undefined, "and no wall again");
  assert.equal(back.hash, before.hash, "without the wall: the same image as before");
});

test("wheel zoom and shift-drag pan change the camera", async () => {
  const before = await settledAfter(0);
  const box = await page.locator("#view").boundingBox();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.mouse.wheel(0, -300);
  const zoomed = await settledAfter(before.seq);
  const dist = (c) => Math.hypot(...c.position.map((p, i) => p - c.focal_point[i]));
  assert.ok(dist(zoomed.camera) < dist(before.camera) * 0.9, "wheel up dollies in");
  await page.keyboard.down("Shift");
  await page.mouse.down();
  await page.mouse.move(box.x + box.width / 2 + 60, box.y + box.height / 2 + 30, { steps: 5 });
  await page.mouse.up();
  await page.keyboard.up("Shift");
  const panned = await settledAfter(zoomed.seq);
  assert.notDeepEqual(panned.camera.focal_point, zoomed.camera.focal_point, "pan moves the focal point");
  assert.ok(Math.abs(dist(panned.camera) - dist(zoomed.camera)) < 1e-6 * dist(zoomed.camera), "pan keeps the distance");
  await page.click("#reset-camera");
  await settledAfter(panned.seq);
});

test("editing the transfer function re-renders a different image", async () => {
  const before = await settledAfter(0);
  // Drag the right end point of the opacity curve from 0.5 to the top (opacity 1).
  const p = await page.evaluate(() => window.cvr.editor.clientPoint(1));
  const top = await page.evaluate(() => window.cvr.editor.clientPoint(1).y -
    0.5 * (window.cvr.editor.area().y1 - window.cvr.editor.area().y0));
  await page.mouse.move(p.x, p.y);
  await page.mouse.down();
  await page.mouse.move(p.x, top, { steps: 4 });
  await page.mouse.up();
  const s = await settledAfter(before.seq);
  const pts = await page.evaluate(() => window.cvr.state.lastBody.transfer_function.opacity_points);
  assert.ok(Math.abs(pts[pts.length - 1] - 1) < 0.02, `last opacity point dragged to 1 (${pts})`);
  assert.notEqual(s.hash, before.hash, "more opacity gives a different image");
  assert.ok(s.opaque >= before.opaque, "and at least as much coverage");
  // A preset change re-renders too.
  await page.selectOption("#preset", "Grayscale");
  const g = await settledAfter(s.seq);
  assert.notEqual(g.hash, s.hash, "another colour preset gives a different image");
  await shot("03-tf-edited");
});

test("a bad request shows the server's JSON error message", async () => {
  const before = await settledAfter(0);
  await page.fill("#unit-distance", "-1");
  await page.dispatchEvent("#unit-distance", "change");
  await page.waitForSelector("#error:not([hidden])", { timeout: 10000 });
  const shownText = await page.textContent("#error");
  // The same body straight to the daemon: the page must show its message.
  const body = await page.evaluate(() => window.cvr.state.lastBody);
  const r = await fetch(`${base}/v1/grids/${GRID}/render`, {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
  assert.ok(r.status >= 400 && r.status < 500, `the daemon rejects unit_distance -1 (${r.status})`);
  const err = (await r.json()).error;
  assert.ok(err && err.message, "the daemon sent a JSON error");
  assert.ok(shownText.includes(err.message), `page shows "${err.message}" (shows "${shownText}")`);
  assert.ok(shownText.includes(String(r.status)), "and the HTTP status");
  await shot("04-error");
  await page.fill("#unit-distance", "1");
  await page.dispatchEvent("#unit-distance", "change");
  await settledAfter(before.seq);
  assert.equal(await page.isHidden("#error"), true, "the error clears after a good render");
});

test("a grid of several blocks is listed with its blocks and renders as the one-block grid", async () => {
  const BLOCKS = `${GRID}_blocks`;
  const r = await fetch(base + "/v1/grids", {
    method: "POST", headers: { "Content-Type": "application/json" },
    body: JSON.stringify({ id: BLOCKS, generator: { name: "warped_box", dims: [24, 20, 16], blocks: [2, 2, 1] } }),
  });
  assert.equal(r.status, 201, `POST /v1/grids (blocks): ${r.status} ${await r.text()}`);
  await page.goto(`${base}/#grid=${BLOCKS}&field=scalar`);
  await page.reload();
  const s = await settledAfter(0);
  assert.equal(await page.inputValue("#grid"), BLOCKS);
  assert.match(await page.textContent(`#grid option[value="${BLOCKS}"]`), /4 blocks/, "the menu says how many blocks");
  assert.equal(await page.textContent("#g-nblocks"), "4", "the info panel counts the blocks");
  const items = await page.$$eval("#g-blocks li", (ls) => ls.map((l) => l.textContent));
  assert.equal(items.length, 4, `the info panel lists every block: ${items}`);
  for (const t of items) assert.match(t, /^\d+x\d+x\d+, \d+ vertices$/);
  assert.ok(s.opaque > 0.02, `the image shows the grid (opaque fraction ${s.opaque})`);
  // The same request for the one-block grid: the images agree within 1/255
  // (on an opaque background: the canvas keeps premultiplied pixels, which
  // would magnify a difference of one in a faint pixel).
  const diff = await page.evaluate(async (ids) => {
    const body = JSON.stringify({ ...window.cvr.state.lastBody, background: [0, 0, 0, 1] });
    const px = async (id) => {
      const b = await (await fetch(`/v1/grids/${id}/render`, { method: "POST", body,
        headers: { "Content-Type": "application/json" } })).blob();
      const bmp = await createImageBitmap(b);
      const cv = new OffscreenCanvas(bmp.width, bmp.height), cx = cv.getContext("2d");
      cx.drawImage(bmp, 0, 0);
      return cx.getImageData(0, 0, bmp.width, bmp.height).data;
    };
    const a = await px(ids[0]), b = await px(ids[1]);
    let m = 0;
    for (let i = 0; i < a.length; i++) m = Math.max(m, Math.abs(a[i] - b[i]));
    return { m, n: a.length === b.length, body };
  }, [GRID, BLOCKS]);
  assert.ok(diff.n, "same image size");
  assert.ok(diff.m <= 1, `the blocks render as the one-block grid (max channel difference ${diff.m}; request ${diff.body})`);
  await shot("05-blocks");
  await page.goto(`${base}/#grid=${GRID}&field=scalar`);
  await page.reload();
  await settledAfter(0);
  await fetch(`${base}/v1/grids/${BLOCKS}`, { method: "DELETE" });
});

test("follow mode picks up the generations pushed by `cvr stream`", async () => {
  const before = await settledAfter(0);
  await page.check("#follow");
  const res = await run(CVR, ["--server", base, "stream", GRID, "--frames", "6", "--fps", "8", "--keep"]);
  assert.equal(res.code, 0, `cvr stream failed: ${res.stderr}`);
  const m = res.stdout.match(/generations (\d+)\.\.(\d+)/);
  assert.ok(m, `cvr stream reports generations: ${res.stdout}`);
  const last = Number(m[2]);
  await page.waitForFunction((g) => window.cvr.state.shownGeneration >= g && !window.cvr.state.inflight,
                             last, { timeout: 15000 });
  const s = await shown();
  assert.ok(s.generation > before.generation, `generation advanced ${before.generation} -> ${s.generation}`);
  assert.notEqual(s.hash, before.hash, "the deformed grid renders differently");
  assert.equal(await page.textContent("#s-generation"), String(s.generation), "generation shown in the panel");
  await shot("05-followed");
  await page.uncheck("#follow");
});

test("the save button downloads the current PNG", async () => {
  const s = await settledAfter(0);
  const [dl] = await Promise.all([page.waitForEvent("download"), page.click("#save")]);
  const file = path.join(OUT, "saved.png");
  await dl.saveAs(file);
  const bytes = fs.readFileSync(file);
  assert.equal(createHash("sha256").update(bytes).digest("hex"), s.hash, "the saved file is the image on screen");
  assert.match(dl.suggestedFilename(), new RegExp(`^${GRID}-scalar-gen\\d+\\.png$`));
});

test("with a token: 401 shown, token entered once, kept for the session", async () => {
  const tokenFile = path.join(OUT, "token.txt");
  fs.writeFileSync(tokenFile, "s3cret-browser-token\n");
  const d = await startDaemon(["--token-file", tokenFile]);
  d.headers = { Authorization: "Bearer s3cret-browser-token" };
  await createGrid(d.url, d.headers);
  const p2 = await context.newPage();
  await p2.goto(`${d.url}/#grid=${GRID}`);
  await p2.waitForSelector("#error:not([hidden])", { timeout: 10000 });
  assert.match(await p2.textContent("#error"), /401/);
  await p2.fill("#token", "s3cret-browser-token");
  await p2.click("#token-set");
  await p2.waitForFunction(() => window.cvr.state.seq > 0 && window.cvr.state.shownRes === "full", null, { timeout: 20000 });
  assert.equal(await p2.evaluate(() => sessionStorage.getItem("cvr.token")), "s3cret-browser-token");
  await p2.reload();
  await p2.waitForFunction(() => window.cvr.state.seq > 0, null, { timeout: 20000 });
  assert.equal(await p2.isHidden("#error"), true, "after a reload the kept token still works");
  await p2.screenshot({ path: path.join(OUT, "06-token.png") });
  await p2.close();
});

test("the page made no foreign requests and threw no errors", () => {
  assert.deepEqual(foreign, [], "nothing fetched from outside the daemon");
  assert.deepEqual(pageErrors, []);
});
