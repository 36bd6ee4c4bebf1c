/* tfedit.js - the opacity-curve editor drawn on a canvas.
 *
 * Points are {x, y} with x the normalised scalar (0 = range low, 1 = range
 * high) and y the opacity, both in [0,1], sorted by x; the two end points
 * keep x = 0 and x = 1 (the server rescales points from their own first..last
 * span to the range, PROTOCOL §3, so the ends must stay at the range ends).
 * Behind the curve: the field's histogram (log counts) when the server gives
 * one, and a colour bar of the preset.  onChange(points, live) fires while
 * dragging (live = true) and once more when the drag ends (live = false).
 */
"use strict";
var CvrTfEditor = (function () {
  var PAD = 8, BAR = 10, HIT = 9;

  function Editor(canvas, onChange) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.onChange = onChange;
    this.points = [{ x: 0, y: 0 }, { x: 1, y: 0.5 }];
    this.histogram = null;   /* {counts: [...], lo, hi} over data values, or null */
    this.range = [0, 1];     /* the scalar span of x = 0..1 */
    this.colours = null;     /* [[s, r, g, b], ...] with s in [0,1], or null */
    this.drag = -1;
    var self = this;
    canvas.addEventListener("pointerdown", function (e) { self.down(e); });
    canvas.addEventListener("pointermove", function (e) { self.move(e); });
    canvas.addEventListener("pointerup", function (e) { self.up(e); });
    canvas.addEventListener("pointercancel", function (e) { self.up(e); });
    canvas.addEventListener("dblclick", function (e) { self.remove(e); });
    this.draw();
  }

  Editor.prototype.area = function () {
    var w = this.canvas.width, h = this.canvas.height;
    return { x0: PAD, x1: w - PAD, y0: PAD, y1: h - PAD - BAR - 4 };
  };
  Editor.prototype.toPixel = function (p) {
    var a = this.area();
    return { x: a.x0 + p.x * (a.x1 - a.x0), y: a.y1 - p.y * (a.y1 - a.y0) };
  };
  Editor.prototype.fromEvent = function (e) {
    var r = this.canvas.getBoundingClientRect(), a = this.area();
    var px = (e.clientX - r.left) * this.canvas.width / r.width;
    var py = (e.clientY - r.top) * this.canvas.height / r.height;
    return { px: px, py: py,
             x: Math.min(1, Math.max(0, (px - a.x0) / (a.x1 - a.x0))),
             y: Math.min(1, Math.max(0, (a.y1 - py) / (a.y1 - a.y0))) };
  };
  /* Client (page) coordinates of point i: for tests and keyboard-less users. */
  Editor.prototype.clientPoint = function (i) {
    var r = this.canvas.getBoundingClientRect(), p = this.toPixel(this.points[i]);
    return { x: r.left + p.x * r.width / this.canvas.width, y: r.top + p.y * r.height / this.canvas.height };
  };
  Editor.prototype.nearest = function (q) {
    var best = -1, bd = HIT * HIT;
    for (var i = 0; i < this.points.length; i++) {
      var p = this.toPixel(this.points[i]), dx = p.x - q.px, dy = p.y - q.py;
      if (dx * dx + dy * dy <= bd) { bd = dx * dx + dy * dy; best = i; }
    }
    return best;
  };

  Editor.prototype.down = function (e) {
    var q = this.fromEvent(e), i = this.nearest(q);
    if (i < 0) {   /* add a point where the user clicked */
      if (q.x <= 0 || q.x >= 1) return;
      i = 0;
      while (i < this.points.length && this.points[i].x < q.x) i++;
      this.points.splice(i, 0, { x: q.x, y: q.y });
    }
    this.drag = i;
    this.canvas.setPointerCapture(e.pointerId);
    this.draw();
    this.onChange(this.getPoints(), true);
    e.preventDefault();
  };
  Editor.prototype.move = function (e) {
    if (this.drag < 0) return;
    var q = this.fromEvent(e), i = this.drag, n = this.points.length, p = this.points[i];
    if (i > 0 && i < n - 1) {   /* interior points move in x between their neighbours */
      var lo = this.points[i - 1].x, hi = this.points[i + 1].x;
      p.x = Math.min(hi, Math.max(lo, q.x));
    }
    p.y = q.y;
    this.draw();
    this.onChange(this.getPoints(), true);
  };
  Editor.prototype.up = function (e) {
    if (this.drag < 0) return;
    this.drag = -1;
    this.draw();
    this.onChange(this.getPoints(), false);
  };
  Editor.prototype.remove = function (e) {
    var i = this.nearest(this.fromEvent(e));
    if (i > 0 && i < this.points.length - 1) {
      this.points.splice(i, 1);
      this.draw();
      this.onChange(this.getPoints(), false);
    }
  };

  Editor.prototype.getPoints = function () {
    return this.points.map(function (p) { return { x: p.x, y: p.y }; });
  };
  Editor.prototype.setPoints = function (pts) {
    this.points = pts.map(function (p) { return { x: p.x, y: p.y }; });
    this.draw();
  };
  /* counts over [lo, hi] in data units (equal-width bins), or null. */
  Editor.prototype.setHistogram = function (h) { this.histogram = h; this.draw(); };
  Editor.prototype.setRange = function (lo, hi) { this.range = [lo, hi]; this.draw(); };
  Editor.prototype.setColours = function (stops) { this.colours = stops; this.draw(); };

  function colourAt(stops, s) {
    if (s <= stops[0][0]) return stops[0].slice(1);
    for (var i = 1; i < stops.length; i++) {
      if (s <= stops[i][0]) {
        var a = stops[i - 1], b = stops[i], t = (s - a[0]) / ((b[0] - a[0]) || 1);
        return [a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2]), a[3] + t * (b[3] - a[3])];
      }
    }
    return stops[stops.length - 1].slice(1);
  }

  Editor.prototype.draw = function () {
    var c = this.ctx, a = this.area(), w = this.canvas.width, h = this.canvas.height;
    c.clearRect(0, 0, w, h);
    c.fillStyle = "#15171a";
    c.fillRect(0, 0, w, h);
    var hist = this.histogram, span = this.range[1] - this.range[0];
    if (hist && hist.counts.length && span > 0) {   /* log scale: CFD fields are peaky */
      var n = hist.counts.length, max = 0, bw = (hist.hi - hist.lo) / n;
      for (var i = 0; i < n; i++) max = Math.max(max, Math.log1p(hist.counts[i]));
      c.fillStyle = "#3a4350";
      for (i = 0; i < n && max > 0; i++) {   /* place each bin by its data values */
        var u0 = (hist.lo + i * bw - this.range[0]) / span, u1 = (hist.lo + (i + 1) * bw - this.range[0]) / span;
        u0 = Math.max(0, u0); u1 = Math.min(1, u1);
        if (u1 <= u0) continue;
        var bh = Math.log1p(hist.counts[i]) / max * (a.y1 - a.y0);
        var x0 = a.x0 + u0 * (a.x1 - a.x0), x1 = a.x0 + u1 * (a.x1 - a.x0);
        c.fillRect(x0, a.y1 - bh, Math.max(1, x1 - x0 - 0.5), bh);
      }
    }
    if (this.colours) {
      for (var x = a.x0; x < a.x1; x++) {
        var rgb = colourAt(this.colours, (x - a.x0) / (a.x1 - a.x0));
        c.fillStyle = "rgb(" + rgb.map(function (v) { return Math.round(v * 255); }).join(",") + ")";
        c.fillRect(x, h - PAD - BAR, 1, BAR);
      }
    }
    c.strokeStyle = "#555";
    c.strokeRect(a.x0 - 0.5, a.y0 - 0.5, a.x1 - a.x0 + 1, a.y1 - a.y0 + 1);
    c.strokeStyle = "#f0f0f0";
    c.lineWidth = 1.5;
    c.beginPath();
    for (i = 0; i < this.points.length; i++) {
      var p = this.toPixel(this.points[i]);
      if (i) c.lineTo(p.x, p.y); else c.moveTo(p.x, p.y);
    }
    c.stroke();
    for (i = 0; i < this.points.length; i++) {
      p = this.toPixel(this.points[i]);
      c.fillStyle = i === this.drag ? "#ffcc33" : "#ffffff";
      c.beginPath();
      c.arc(p.x, p.y, 4, 0, 2 * Math.PI);
      c.fill();
    }
  };

  return Editor;
})();
