#!/usr/bin/python3
"""Compare cvrd's image of a PLOT3D data set with VTK's ZSweep (or ray-cast)
unstructured-grid volume mapper, same camera and transfer function.

Not part of the test suite (VTK is no dependency of cvr). Needs Debian's
python3-vtk9, python3-numpy and xvfb:
    apt-get install python3-vtk9 python3-numpy xvfb
    xvfb-run -a /usr/bin/python3 tests/vtk/compare.py build/server/cvrd \\
        ../shared/data/lox-post/postxyz.bin ../shared/data/lox-post/postq.bin \\
        --function 153 --field velocity_magnitude

The VTK side is the peer setup of the paper's figures: green -> red colour,
opacity 0 -> 0.5 over the field's range, unit distance 1, black background,
ResetCamera + Azimuth 30 + Elevation 20 + OrthogonalizeViewUp. The exact VTK
camera is handed to cvrd, whose image is put over the same black background.
Prints the per-pixel error (0..255, max over r, g, b): mean, 99th percentile,
max, over the pixels either image covers. Images are written only with --out.
"""
import argparse, json, os, subprocess, sys, tempfile

import vtk
from vtk.util.numpy_support import numpy_to_vtk, vtk_to_numpy
import numpy as np

ap = argparse.ArgumentParser()
ap.add_argument("cvrd")
ap.add_argument("xyz")
ap.add_argument("q")
ap.add_argument("--function", type=int, default=100, help="VTK PLOT3D function (100 density, 153 |velocity|)")
ap.add_argument("--field", default="density", help="the same quantity's cvr field name")
ap.add_argument("--size", type=int, default=500)
ap.add_argument("--mapper", default="zs", choices=["zs", "rc"])
ap.add_argument("--out", help="directory for vtk.png, cvr.png and diff.png")
a = ap.parse_args()

r = vtk.vtkMultiBlockPLOT3DReader()
r.SetXYZFileName(a.xyz); r.SetQFileName(a.q); r.AutoDetectFormatOn()
r.SetScalarFunctionNumber(a.function); r.Update()
sg = r.GetOutput().GetBlock(0)
lo, hi = sg.GetPointData().GetScalars().GetRange()
tri = vtk.vtkDataSetTriangleFilter(); tri.SetInputData(sg); tri.Update()
ctf = vtk.vtkColorTransferFunction(); ctf.AddRGBPoint(lo, 0, 1, 0); ctf.AddRGBPoint(hi, 1, 0, 0)
otf = vtk.vtkPiecewiseFunction(); otf.AddPoint(lo, 0.0); otf.AddPoint(hi, 0.5)
prop = vtk.vtkVolumeProperty(); prop.SetColor(ctf); prop.SetScalarOpacity(otf)
if a.mapper == "rc":
    m = vtk.vtkUnstructuredGridVolumeRayCastMapper(); m.AutoAdjustSampleDistancesOff(); m.SetImageSampleDistance(1.0)
else:
    m = vtk.vtkUnstructuredGridVolumeZSweepMapper()
m.SetInputConnection(tri.GetOutputPort())
vol = vtk.vtkVolume(); vol.SetMapper(m); vol.SetProperty(prop)
ren = vtk.vtkRenderer(); ren.AddVolume(vol); ren.SetBackground(0, 0, 0)
rw = vtk.vtkRenderWindow(); rw.SetOffScreenRendering(1); rw.AddRenderer(ren); rw.SetSize(a.size, a.size)
ren.ResetCamera(); cam = ren.GetActiveCamera(); cam.Azimuth(30); cam.Elevation(20); cam.OrthogonalizeViewUp()
ren.ResetCameraClippingRange()
rw.Render()
w2i = vtk.vtkWindowToImageFilter(); w2i.SetInput(rw); w2i.ReadFrontBufferOff(); w2i.Update()
img = w2i.GetOutput()
nx, ny, _ = img.GetDimensions()
v = vtk_to_numpy(img.GetPointData().GetScalars()).reshape(ny, nx, -1)[::-1, :, :3].astype(float)  # row 0 on top

req = {"grid": {"plot3d": {"xyz": os.path.abspath(a.xyz), "q": os.path.abspath(a.q)}}, "field": a.field,
       "width": a.size, "height": a.size,
       "camera": {"position": list(cam.GetPosition()), "focal_point": list(cam.GetFocalPoint()),
                  "view_up": list(cam.GetViewUp()), "view_angle": cam.GetViewAngle()},
       "transfer_function": {"rgb_points": [lo, 0, 1, 0, hi, 1, 0, 0], "opacity_points": [lo, 0, hi, 0.5],
                             "unit_distance": 1.0},
       "background": [0, 0, 0, 1]}
with tempfile.TemporaryDirectory() as td:
    rq = os.path.join(td, "req.json"); png = os.path.join(td, "cvr.png")
    with open(rq, "w") as f:
        json.dump(req, f)
    subprocess.run([a.cvrd, "render", rq, "-o", png], check=True)
    pr = vtk.vtkPNGReader(); pr.SetFileName(png); pr.Update()
    ci = pr.GetOutput()
    c = vtk_to_numpy(ci.GetPointData().GetScalars()).reshape(ny, nx, -1)[::-1, :, :3].astype(float)
    if a.out:
        os.makedirs(a.out, exist_ok=True)
        subprocess.run(["cp", png, os.path.join(a.out, "cvr.png")], check=True)
err = np.abs(c - v).max(axis=2)
cover = (c.max(axis=2) > 0) | (v.max(axis=2) > 0)
e = err[cover]
print(json.dumps({"data": os.path.basename(a.xyz), "function": a.function, "range": [lo, hi], "mapper": a.mapper,
                  "pixels": int(cover.sum()), "mean": round(float(e.mean()), 2),
                  "p99": round(float(np.percentile(e, 99)), 1), "max": int(e.max())}))
if a.out:
    for name, arr in (("vtk.png", v), ("diff.png", np.repeat(np.minimum(255, 4 * err)[:, :, None], 3, axis=2))):
        im = vtk.vtkImageData(); im.SetDimensions(nx, ny, 1)
        im.GetPointData().SetScalars(numpy_to_vtk(arr[::-1].reshape(-1, 3).astype(np.uint8)))
        pw = vtk.vtkPNGWriter(); pw.SetFileName(os.path.join(a.out, name)); pw.SetInputData(im); pw.Write()
