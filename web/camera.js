/* camera.js - the VTK camera of PROTOCOL §2 on the page side.
 *
 * A camera is {position, focal_point, view_up, view_angle} (arrays of 3
 * numbers, degrees), the object the render request's "camera" takes.  reset()
 * is vtkRenderer::ResetCamera on grid bounds exactly as server/core/camera.c
 * does it (so the page's first image equals the server's default camera);
 * azimuth/elevation are vtkCamera's; orbit/dolly/pan are what
 * vtkInteractorStyleTrackballCamera does for a mouse drag / wheel / shift-drag.
 */
"use strict";
var CvrCamera = (function () {
  var DEG = Math.PI / 180;
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function add(a, b) { return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]; }
  function scale(a, s) { return [a[0] * s, a[1] * s, a[2] * s]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function norm(a) { var n = Math.sqrt(dot(a, a)); return n > 0 ? scale(a, 1 / n) : a.slice(); }

  /* Rotate p about the unit axis through centre by deg degrees (right hand). */
  function rotateAbout(p, centre, axis, deg) {
    var k = norm(axis);
    if (dot(k, k) === 0) return p.slice();
    var v = sub(p, centre), c = Math.cos(deg * DEG), s = Math.sin(deg * DEG);
    var kv = cross(k, v), kd = dot(k, v) * (1 - c);
    return [0, 1, 2].map(function (a) { return centre[a] + v[a] * c + kv[a] * s + k[a] * kd; });
  }

  function initial() {
    return { position: [0, 0, 1], focal_point: [0, 0, 0], view_up: [0, 1, 0], view_angle: 30 };
  }

  /* ResetCamera(bounds) for an image of aspect = width / height. */
  function reset(cam, bounds, aspect) {
    /* The daemon holds bounds as float32 and prints them shortest-round-trip:
     * fround recovers the exact floats, so this camera equals the daemon's. */
    var b = bounds.map(Math.fround), centre = [], r2 = 0;
    for (var a = 0; a < 3; a++) {
      centre.push(0.5 * (b[2 * a] + b[2 * a + 1]));
      var w = b[2 * a + 1] - b[2 * a];
      r2 += w * w;
    }
    var radius = Math.sqrt(r2 === 0 ? 1 : r2) * 0.5;
    var angle = cam.view_angle * DEG;
    if (aspect < 1) angle = 2 * Math.atan(Math.tan(angle * 0.5) * aspect);
    var distance = radius / Math.sin(angle * 0.5);
    var vn = sub(cam.position, cam.focal_point);
    vn = dot(vn, vn) === 0 ? [0, 0, 1] : norm(vn);
    var up = cam.view_up.slice();
    if (Math.abs(dot(norm(up), vn)) > 0.999) up = [-up[2], up[0], up[1]];
    return { position: add(centre, scale(vn, distance)), focal_point: centre, view_up: up,
             view_angle: cam.view_angle };
  }

  function azimuth(cam, deg) {
    var c = copy(cam);
    c.position = rotateAbout(cam.position, cam.focal_point, cam.view_up, deg);
    return c;
  }

  function elevation(cam, deg) {
    var vpn = norm(sub(cam.position, cam.focal_point));
    var side = norm(cross(cam.view_up, vpn));
    var c = copy(cam);
    c.position = rotateAbout(cam.position, cam.focal_point, scale(side, -1), deg);
    return c;
  }

  /* vtkCamera::OrthogonalizeViewUp: view_up becomes the screen's true up. */
  function orthogonalize(cam) {
    var d = norm(sub(cam.focal_point, cam.position));
    var r = norm(cross(d, cam.view_up));
    var c = copy(cam);
    c.view_up = norm(cross(r, d));
    return c;
  }

  /* Trackball rotate for a drag of (dx, dy) CSS pixels in a w x h view
   * (dy positive = pointer moved down).  VTK: 200 degrees per view width. */
  function orbit(cam, dx, dy, w, h) {
    var c = azimuth(cam, -200 * dx / w);
    c = elevation(c, 200 * dy / h);
    return orthogonalize(c);
  }

  /* Move towards the focal point: factor > 1 closer (vtkCamera::Dolly). */
  function dolly(cam, factor) {
    var v = sub(cam.focal_point, cam.position);
    var c = copy(cam);
    c.position = sub(cam.focal_point, scale(v, 1 / factor));
    return c;
  }

  /* Translate camera and focal point so the scene follows the pointer. */
  function pan(cam, dx, dy, w, h) {
    var v = sub(cam.focal_point, cam.position), dist = Math.sqrt(dot(v, v));
    var d = norm(v), r = norm(cross(d, cam.view_up)), u = cross(r, d);
    var worldPerPixel = 2 * dist * Math.tan(cam.view_angle * DEG / 2) / h;
    var move = add(scale(r, -dx * worldPerPixel), scale(u, dy * worldPerPixel));
    var c = copy(cam);
    c.position = add(cam.position, move);
    c.focal_point = add(cam.focal_point, move);
    return c;
  }

  function copy(cam) {
    return { position: cam.position.slice(), focal_point: cam.focal_point.slice(),
             view_up: cam.view_up.slice(), view_angle: cam.view_angle };
  }

  function equal(a, b) {
    if (!a || !b) return false;
    for (var i = 0; i < 3; i++)
      if (a.position[i] !== b.position[i] || a.focal_point[i] !== b.focal_point[i] ||
          a.view_up[i] !== b.view_up[i]) return false;
    return a.view_angle === b.view_angle;
  }

  return { initial: initial, reset: reset, azimuth: azimuth, elevation: elevation,
           orthogonalize: orthogonalize, orbit: orbit, dolly: dolly, pan: pan, copy: copy,
           equal: equal };
})();
