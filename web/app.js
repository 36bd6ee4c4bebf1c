/* app.js - the cvrd page: grid and field choice, camera interaction, the
 * transfer function, render requests and their timings, follow mode.
 *
 * Requests: at most one render is in flight.  A wish for a new image while
 * one is in flight is recorded in state.want ("low" or "full", latest wins)
 * and sent when the in-flight one returns, so a fast drag never queues up
 * stale frames.  While the pointer moves the page asks for 1/LOW_DIV of the
 * view's resolution; IDLE_MS after it stops, for full resolution.
 * Follow mode polls GET /v1/grids/{id} (one poll at a time) and re-renders
 * when the generation differs from the one on screen.  The colour presets
 * (names for the menu, the renderer's colours for the colour bar) come from GET /v1/presets
 * before the grids are listed.
 * Test hooks: window.cvr (state, editor, requestRender) and the image's
 * data-seq / data-generation / data-res attributes.
 */
"use strict";
(function () {
  var LOW_DIV = 4, IDLE_MS = 200, POLL_MS = 250;
  var PRESETS = null;   /* name -> [[s, r, g, b], ...], s in [0,1]: GET /v1/presets */
  var DEFAULT_POINTS = [{ x: 0, y: 0 }, { x: 1, y: 0.5 }];

  var $ = function (id) { return document.getElementById(id); };
  var el = {
    grid: $("grid"), field: $("field"), follow: $("follow"), shade: $("shade"), wall: $("wall"), image: $("image"), view: $("view"),
    error: $("error"), busy: $("busy"), preset: $("preset"), lo: $("range-lo"), hi: $("range-hi"),
    unit: $("unit-distance"), token: $("token"), conn: $("conn"), note: $("tf-note")
  };

  var state = {
    token: sessionStorage.getItem("cvr.token") || "",
    grids: [], grid: null, field: "", camera: null,
    inflight: false, want: null, seq: 0, requests: 0,
    shownGeneration: null, shownCamera: null, shownRes: null, imageUrl: null,
    lastBody: null, polling: false, histogramSupported: null
  };
  var editor = new CvrTfEditor($("tf-canvas"), function (pts, live) { requestRender(live ? "low" : "full"); });

  /* ---- HTTP ---------------------------------------------------------- */

  function headers(json) {
    var h = {};
    if (json) h["Content-Type"] = "application/json";
    if (state.token) h["Authorization"] = "Bearer " + state.token;
    return h;
  }

  /* Resolve with the Response on 2xx; reject with Error(message) carrying
   * .status and .info = the server's {code, message, field}. */
  function api(method, path, body) {
    return fetch(path, { method: method, headers: headers(body !== undefined),
                         body: body === undefined ? undefined : JSON.stringify(body), cache: "no-store" })
      .then(function (r) {
        if (r.ok) return r;
        return r.text().then(function (text) {
          var info = null;
          try { info = JSON.parse(text).error; } catch (e) { /* not JSON */ }
          var msg = info && info.message ? info.message : (text || r.statusText);
          var err = new Error(msg);
          err.status = r.status;
          err.info = info;
          throw err;
        });
      }, function (e) {
        var err = new Error("cannot reach the daemon: " + e.message);
        err.status = 0;
        throw err;
      });
  }

  function showError(e, what) {
    var s = (what ? what + ": " : "") + (e.status ? "HTTP " + e.status + " " : "") +
            (e.info && e.info.code ? e.info.code + ": " : "") + e.message +
            (e.info && e.info.field ? " [field " + e.info.field + "]" : "");
    if (e.status === 401) s += "\nEnter the daemon's token in the panel.";
    el.error.textContent = s;
    el.error.hidden = false;
    if (e.status === 401) el.token.focus();
  }
  function clearError() { el.error.hidden = true; el.error.textContent = ""; }

  /* ---- grids and fields ---------------------------------------------- */

  function hashParams() {
    var out = {};
    location.hash.replace(/^#/, "").split("&").forEach(function (kv) {
      var i = kv.indexOf("=");
      if (i > 0) out[decodeURIComponent(kv.slice(0, i))] = decodeURIComponent(kv.slice(i + 1));
    });
    return out;
  }
  function writeHash() {
    if (!state.grid) return;
    history.replaceState(null, "", "#grid=" + encodeURIComponent(state.grid.id) +
                         "&field=" + encodeURIComponent(state.field));
  }

  /* The daemon's presets into the menu (once; kept across token changes). */
  function loadPresets() {
    if (PRESETS) return Promise.resolve(true);
    return api("GET", "/v1/presets").then(function (r) { return r.json(); }).then(function (j) {
      var map = {};
      el.preset.innerHTML = "";
      (j.presets || []).forEach(function (p) {
        /* the renderer's colours (its compiled pieces: linear in RGB between
         * them, whatever the preset's colour space), over the preset's own s range */
        var v = p.colors || p.rgb_points, n = v.length / 4, s0 = v[0], s1 = v[v.length - 4], stops = [];
        for (var i = 0; i < n; i++)
          stops.push([(v[4 * i] - s0) / ((s1 - s0) || 1), v[4 * i + 1], v[4 * i + 2], v[4 * i + 3]]);
        map[p.name] = stops;
        var o = document.createElement("option");
        o.value = o.textContent = p.name;
        el.preset.appendChild(o);
      });
      PRESETS = map;
      el.preset.dataset.source = "/v1/presets";
      editor.setColours(PRESETS[el.preset.value]);
      return true;
    }).catch(function (e) { showError(e, "list presets"); return false; });
  }

  function loadGrids(prefer) {
    return api("GET", "/v1/grids").then(function (r) { return r.json(); }).then(function (j) {
      state.grids = j.grids || [];
      el.grid.innerHTML = "";
      state.grids.forEach(function (g) {
        var o = document.createElement("option");
        o.value = g.id;
        o.textContent = g.id + " (" + gridShape(g) + ")";
        el.grid.appendChild(o);
      });
      if (!state.grids.length) {
        showError({ message: "the daemon has no grids: load one with 'cvr load ID --plot3d FILE'" });
        return;
      }
      var want = prefer && prefer.grid, pick = state.grids[0];
      state.grids.forEach(function (g) { if (g.id === want) pick = g; });
      el.grid.value = pick.id;
      selectGrid(pick, prefer && prefer.field);
    }).catch(function (e) { showError(e, "list grids"); });
  }

  /* "40x32x32" for one block, "8 blocks" for several. */
  function gridShape(g) {
    var blocks = g.blocks || [];
    if (blocks.length > 1) return blocks.length + " blocks";
    return (g.dims || (blocks[0] && blocks[0].dims) || []).join("x");
  }

  /* The info panel: vertex count and the blocks (a grid of several blocks
   * renders as one volume; each is listed with its dims). */
  function showGridInfo(g) {
    var blocks = g.blocks || [];
    $("g-vertices").textContent = g.vertices !== undefined ? g.vertices : "-";
    $("g-nblocks").textContent = blocks.length || 1;
    var list = $("g-blocks");
    list.innerHTML = "";
    if (blocks.length < 2) return;
    blocks.forEach(function (b, i) {
      var li = document.createElement("li");
      li.textContent = b.dims.join("x") + ", " + b.vertices + " vertices";
      li.dataset.block = i;
      list.appendChild(li);
    });
  }

  function selectGrid(g, field) {
    var changed = !state.grid || state.grid.id !== g.id;
    state.grid = g;
    showGridInfo(g);
    el.field.innerHTML = "";
    (g.fields || []).forEach(function (f) {
      var o = document.createElement("option");
      o.value = o.textContent = f;
      el.field.appendChild(o);
    });
    var f = field && g.fields.indexOf(field) >= 0 ? field : (g.fields[0] || "");
    el.field.value = f;
    if (changed) resetCamera(false);
    selectField(f);
  }

  function selectField(f) {
    state.field = f;
    resetRange();
    loadHistogram();
    writeHash();
    requestRender("full");
  }

  function fieldRange() {
    var r = state.grid && state.grid.field_ranges && state.grid.field_ranges[state.field];
    return r && isFinite(r[0]) && isFinite(r[1]) ? r : [0, 1];
  }
  /* The inputs show 6 digits; the exact data range is kept beside them and
   * used for as long as the user has not typed another value. */
  function setRangeInput(input, v) {
    input.value = String(+v.toPrecision(6));
    input.dataset.exact = v;
    input.dataset.shown = input.value;
  }
  function rangeValue(input) {
    if (input.dataset.shown === input.value) return +input.dataset.exact;
    return parseFloat(input.value);
  }
  function resetRange() {
    var r = fieldRange();
    setRangeInput(el.lo, r[0]);
    setRangeInput(el.hi, r[1]);
    editor.setRange(r[0], r[1]);
  }
  function tfRange() {
    var lo = rangeValue(el.lo), hi = rangeValue(el.hi);
    return isFinite(lo) && isFinite(hi) ? [lo, hi] : fieldRange();
  }

  /* The daemon's histogram endpoint; without it the curve is drawn over the
   * range alone (and the note says so). */
  function loadHistogram() {
    editor.setHistogram(null);
    if (!state.grid || !state.field) return;
    var path = "/v1/grids/" + encodeURIComponent(state.grid.id) + "/fields/" +
               encodeURIComponent(state.field) + "/histogram?bins=64";
    var want = state.grid.id + "/" + state.field;
    api("GET", path).then(function (r) { return r.json(); }).then(function (h) {
      if (want !== state.grid.id + "/" + state.field) return;
      state.histogramSupported = true;
      var range = h.range || fieldRange();
      editor.setHistogram({ counts: h.counts || [], lo: range[0], hi: range[1] });
      el.note.textContent = "histogram of " + state.field + " (log counts, " + (h.counts || []).length + " bins)";
    }).catch(function (e) {
      if (e.status === 404 || e.status === 405) {
        state.histogramSupported = false;
        el.note.textContent = "no histogram from this daemon: the curve is drawn over the range only";
      } else {
        el.note.textContent = "histogram unavailable: " + e.message;
      }
    });
  }

  /* ---- camera ---------------------------------------------------------- */

  function viewSize(res) {
    var w = Math.max(1, Math.round(el.view.clientWidth)), h = Math.max(1, Math.round(el.view.clientHeight));
    if (res === "low") {
      w = Math.max(16, Math.round(w / LOW_DIV));
      h = Math.max(16, Math.round(h / LOW_DIV));
    }
    var s = Math.min(1, 8192 / w, 8192 / h, Math.sqrt(16777216 / (w * h)));
    return [Math.max(1, Math.floor(w * s)), Math.max(1, Math.floor(h * s))];
  }

  function resetCamera(render) {
    if (!state.grid) return;
    var s = viewSize("full");
    state.camera = CvrCamera.reset(CvrCamera.initial(), state.grid.bounds, s[0] / s[1]);
    if (render) requestRender("full");
  }

  var idleTimer = null;
  function interacted() {
    requestRender("low");
    clearTimeout(idleTimer);
    idleTimer = setTimeout(function () { requestRender("full"); }, IDLE_MS);
  }

  var drag = null;
  el.view.addEventListener("pointerdown", function (e) {
    if (!state.camera || e.button !== 0) return;
    drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey };
    el.view.setPointerCapture(e.pointerId);
    el.view.classList.add("dragging");
    e.preventDefault();
  });
  el.view.addEventListener("pointermove", function (e) {
    if (!drag) return;
    var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    if (!dx && !dy) return;
    drag.x = e.clientX;
    drag.y = e.clientY;
    var w = el.view.clientWidth, h = el.view.clientHeight;
    state.camera = drag.pan || e.shiftKey ? CvrCamera.pan(state.camera, dx, dy, w, h)
                                          : CvrCamera.orbit(state.camera, dx, dy, w, h);
    interacted();
  });
  function endDrag() {
    if (!drag) return;
    drag = null;
    el.view.classList.remove("dragging");
    clearTimeout(idleTimer);
    requestRender("full");
  }
  el.view.addEventListener("pointerup", endDrag);
  el.view.addEventListener("pointercancel", endDrag);
  el.view.addEventListener("wheel", function (e) {
    if (!state.camera) return;
    e.preventDefault();
    var dy = e.deltaMode === 1 ? e.deltaY * 33 : e.deltaY;
    state.camera = CvrCamera.dolly(state.camera, Math.pow(1.1, -dy / 100));
    interacted();
  }, { passive: false });

  /* ---- render ---------------------------------------------------------- */

  function transferFunction() {
    var r = tfRange(), pts = [];
    editor.getPoints().forEach(function (p) { pts.push(r[0] + p.x * (r[1] - r[0]), p.y); });
    var tf = { preset: el.preset.value, opacity_points: pts, range: r };
    var u = parseFloat(el.unit.value);
    tf.unit_distance = el.unit.value.trim() === "" ? 1 : (isFinite(u) ? u : el.unit.value);
    return tf;
  }

  function renderBody(res) {
    var s = viewSize(res);
    var body = { field: state.field, width: s[0], height: s[1], camera: CvrCamera.copy(state.camera),
                 transfer_function: transferFunction(), shading: el.shade.checked,
                 png_compression: res === "low" ? 0 : 1 };
    if (el.wall.value) body.surfaces = [{ face: el.wall.value }];
    return body;
  }

  function requestRender(res) {
    if (!state.grid || !state.camera) return;
    state.want = res;
    if (!state.inflight) sendRender();
  }

  function num(h, name) {
    var v = h.get(name);
    return v === null ? "-" : (+v).toFixed(2) + " ms";
  }

  function sendRender() {
    var res = state.want;
    state.want = null;
    if (!res || !state.grid) return;
    var body = renderBody(res), id = state.grid.id, t0 = performance.now();
    state.inflight = true;
    state.requests++;
    state.active = (state.active || 0) + 1;   /* fetches really open: for the tests */
    state.maxInflight = Math.max(state.maxInflight || 0, state.active);
    state.lastBody = body;
    el.busy.hidden = false;
    var generation = null, hdrs = null;
    api("POST", "/v1/grids/" + encodeURIComponent(id) + "/render", body).then(function (r) {
      hdrs = r.headers;
      generation = r.headers.get("X-Cvr-Generation");
      return r.blob();
    }).then(function (blob) {
      var url = URL.createObjectURL(blob), old = state.imageUrl;
      state.imageUrl = url;
      state.imageBlob = blob;
      el.image.src = url;
      if (old) setTimeout(function () { URL.revokeObjectURL(old); }, 1000);
      state.seq++;
      state.shownGeneration = generation === null ? null : +generation;
      state.shownCamera = body.camera;
      state.shownRes = res;
      if (res === "low") state.lowSeen = (state.lowSeen || 0) + 1;
      el.image.dataset.seq = state.seq;
      el.image.dataset.generation = generation === null ? "" : generation;
      el.image.dataset.res = res;
      el.image.dataset.width = body.width;
      el.image.dataset.height = body.height;
      $("s-generation").textContent = generation === null ? "-" : generation;
      $("s-size").textContent = body.width + " x " + body.height + (res === "low" ? " (moving)" : "");
      $("s-entry").textContent = num(hdrs, "X-Cvr-Time-Entry");
      $("s-traversal").textContent = num(hdrs, "X-Cvr-Time-Traversal");
      $("s-composite").textContent = num(hdrs, "X-Cvr-Time-Composite");
      $("s-render").textContent = num(hdrs, "X-Cvr-Time-Render");
      $("s-encode").textContent = num(hdrs, "X-Cvr-Time-Encode");
      $("s-roundtrip").textContent = (performance.now() - t0).toFixed(1) + " ms";
      clearError();
    }).catch(function (e) {
      state.errors = (state.errors || 0) + 1;
      showError(e, "render " + id);
    }).then(function () {
      state.active--;
      state.inflight = false;
      el.busy.hidden = true;
      if (state.want) sendRender();
    });
  }

  /* ---- follow mode ------------------------------------------------------ */

  function poll() {
    if (!el.follow.checked || !state.grid || state.polling) return;
    state.polling = true;
    var id = state.grid.id;
    api("GET", "/v1/grids/" + encodeURIComponent(id)).then(function (r) { return r.json(); }).then(function (g) {
      if (!state.grid || g.id !== state.grid.id) return;
      state.grid.generation = g.generation;
      state.grid.bounds = g.bounds;
      /* not while the user drags: the drag's own renders pick up the new generation */
      if (g.generation !== state.shownGeneration && !state.inflight && !state.want && !drag) requestRender("full");
    }).catch(function (e) { showError(e, "follow " + id); }).then(function () {
      state.polling = false;
      if (el.follow.checked) setTimeout(poll, POLL_MS);
    });
  }

  /* ---- wiring ------------------------------------------------------------ */

  el.preset.addEventListener("change", function () {
    editor.setColours(PRESETS[el.preset.value]);
    requestRender("full");
  });
  el.grid.addEventListener("change", function () {
    state.grids.forEach(function (g) { if (g.id === el.grid.value) selectGrid(g); });
  });
  el.field.addEventListener("change", function () { selectField(el.field.value); });
  $("refresh").addEventListener("click", function () {
    loadGrids({ grid: state.grid && state.grid.id, field: state.field });
  });
  [el.lo, el.hi].forEach(function (input) {
    input.addEventListener("change", function () {
      var r = tfRange();
      editor.setRange(r[0], r[1]);
      requestRender("full");
    });
  });
  el.unit.addEventListener("change", function () { requestRender("full"); });
  $("range-reset").addEventListener("click", function () { resetRange(); requestRender("full"); });
  $("tf-reset").addEventListener("click", function () { editor.setPoints(DEFAULT_POINTS); requestRender("full"); });
  $("reset-camera").addEventListener("click", function () { resetCamera(true); });
  el.follow.addEventListener("change", function () { if (el.follow.checked) poll(); });
  el.shade.addEventListener("change", function () { requestRender("full"); });
  el.wall.addEventListener("change", function () { requestRender("full"); });
  $("save").addEventListener("click", function () {
    if (!state.imageUrl) return;
    var a = document.createElement("a");
    a.href = state.imageUrl;
    a.download = (state.grid ? state.grid.id : "cvr") + "-" + state.field + "-gen" +
                 (state.shownGeneration === null ? "" : state.shownGeneration) + ".png";
    document.body.appendChild(a);
    a.click();
    a.remove();
  });
  el.token.value = state.token;
  function useToken() {
    state.token = el.token.value.trim();
    if (state.token) sessionStorage.setItem("cvr.token", state.token);
    else sessionStorage.removeItem("cvr.token");
    clearError();
    var prefer = { grid: state.grid ? state.grid.id : hashParams().grid, field: state.field || hashParams().field };
    loadPresets().then(function (ok) { if (ok) loadGrids(prefer); });
  }
  $("token-set").addEventListener("click", useToken);
  el.token.addEventListener("keydown", function (e) { if (e.key === "Enter") useToken(); });
  var resizeTimer = null;
  new ResizeObserver(function () {
    clearTimeout(resizeTimer);
    resizeTimer = setTimeout(function () { requestRender("full"); }, 150);
  }).observe(el.view);

  fetch("/healthz", { cache: "no-store" }).then(function (r) {
    el.conn.textContent = r.ok ? "connected" : "HTTP " + r.status;
  }, function () { el.conn.textContent = "unreachable"; });
  loadPresets().then(function (ok) { if (ok) loadGrids(hashParams()); });

  window.cvr = { state: state, editor: editor, requestRender: requestRender, camera: CvrCamera,
                 resetCamera: resetCamera };
})();
