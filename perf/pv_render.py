"""pv_render.py - ParaView (pvbatch) volume rendering of one brickwall scene.

Run under pvbatch (software OpenGL under Xvfb is fine):
  xvfb-run -a pvbatch perf/pv_render.py --raw V.raw --dims N[,NY,NZ] \
      --image WxH --out PV.png [--azimuth 30 --elevation 20 --distance 1.5]
      [--view-angle 30] [--tf rainbow|FILE.json] [--range LO,HI]
      [--repeats 5] [--mode Smart|"GPU Based"|"Ray Cast Only"] [--cells]
      [--unit-distance 1]

Loads a raw little-endian u16 volume (x fastest, as brickwall-info --export
writes it) as image data with spacing 1 and origin 0.5, so ParaView's point i
sits at i + 0.5, brickwall's voxel-centre convention (README.md,
"Conventions").  The camera is brickwall's orbit (src/camera.h): focal point
the box centre, eye = centre + distance*diag*(cos e sin a, -cos e cos a,
sin e), view up +z, perspective with the given view angle.  The transfer
function is brickwall's "rainbow" preset (src/tf.c: RGB points on [0, 1] in
RGB space, a linear opacity ramp 0..1), fitted to the volume's data range as
brickwall fits presets, or a ParaView colour-map JSON file (RGBPoints,
Points, ColorSpace) used as given.  Shading is off, the background black,
the scalar opacity unit distance 1 (brickwall's s0).

Renders once (first-frame time), then --repeats times the same view, each
timed with time.perf_counter around Render() plus a glFinish, and prints one
line "pv_render: key=value ..." with the median and the first-frame time.
The final image is saved at exactly WxH with an opaque black background.

Not settable from here: ParaView 5.11's Volume representation has no sample
distance.  Its vtkMultiBlockVolumeMapper makes one vtkSmartVolumeMapper per
block, whose SampleDistance stays -1, which the smart mapper turns into
(sx+sy+sz)/6 = 0.5 voxel, and in a still render (desired update rate below
its interactive rate) it turns the GPU mapper's auto-adjust off: the ray
step is 0.5 voxel along each ray from the box entry, with jittered starts.
The opacity correction is VTK's 1-(1-a)^(step/unit distance), the same
model as brickwall's with unit distance = s0.  With --cells the voxels are
cell data of an (N+1)^3-point grid at origin 0: the box is then [0, N] as
brickwall's (point data at origin 0.5 spans only [0.5, N-0.5]).
"""
# deps: optional paraview vtkmodules numpy -- ParaView's Python (pvbatch)
import argparse
import json
import statistics
import sys
import time
from math import cos, radians, sin, sqrt

# Import before any VTK object is wrapped so mapper objects get their real
# Python class (otherwise they stay vtkAbstractVolumeMapper).
from vtkmodules import vtkRenderingVolumeOpenGL2  # noqa: F401
from paraview import simple

# brickwall's "rainbow" preset, src/tf.c (rainbow_rgb, ramp_alpha).
RAINBOW_RGB = [(0.00, 0, 0, 1), (0.25, 0, 1, 1), (0.50, 0, 1, 0),
               (0.75, 1, 1, 0), (1.00, 1, 0, 0)]
RAMP_ALPHA = [(0.0, 0.0, 0.5, 0.0), (1.0, 1.0, 0.5, 0.0)]


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--raw", required=True, help="raw little-endian u16 file")
    p.add_argument("--dims", required=True, help="N or NX,NY,NZ")
    p.add_argument("--image", default="1024x1024", help="WxH pixels")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--azimuth", type=float, default=30.0)
    p.add_argument("--elevation", type=float, default=20.0)
    p.add_argument("--distance", type=float, default=1.5,
                   help="eye distance in box diagonals")
    p.add_argument("--view-angle", type=float, default=30.0)
    p.add_argument("--tf", default="rainbow",
                   help="'rainbow' or a ParaView colour-map JSON file")
    p.add_argument("--range", default=None,
                   help="LO,HI to fit the preset to (default: data range)")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--mode", default="Smart",
                   help="VolumeRenderingMode (Smart, GPU Based, ...)")
    p.add_argument("--unit-distance", type=float, default=1.0,
                   help="ScalarOpacityUnitDistance (1 = brickwall's s0)")
    p.add_argument("--cells", action="store_true",
                   help="load the voxels as cell data of an (N+1)^3-point "
                   "grid at origin 0 instead of point data at origin 0.5: "
                   "the box is then [0, N] as brickwall's")
    return p.parse_args(argv)


def parse_dims(s):
    v = [int(x) for x in s.split(",")]
    if len(v) == 1:
        v = v * 3
    if len(v) != 3 or min(v) < 2:
        raise SystemExit("pv_render: --dims '%s': want N or NX,NY,NZ >= 2" % s)
    return v


def parse_image(s):
    try:
        w, h = (int(x) for x in s.lower().split("x"))
    except ValueError:
        raise SystemExit("pv_render: --image '%s': want WxH" % s)
    if w < 1 or h < 1:
        raise SystemExit("pv_render: --image '%s': empty" % s)
    return w, h


def load_tf(spec, lo, hi):
    """(rgb points flat list, opacity points flat list, colour space)."""
    if spec == "rainbow":
        rgb, alpha, space = RAINBOW_RGB, RAMP_ALPHA, "RGB"
        # Presets live on [0, 1]; brickwall fits them to the data range.
        rgb = [(lo + x * (hi - lo), r, g, b) for x, r, g, b in rgb]
        alpha = [(lo + x * (hi - lo), a, m, s) for x, a, m, s in alpha]
    else:
        with open(spec) as f:
            obj = json.load(f)
        if isinstance(obj, list):
            obj = obj[0]
        pts = obj["RGBPoints"]
        rgb = [tuple(pts[i:i + 4]) for i in range(0, len(pts), 4)]
        if "Points" in obj:
            pts = obj["Points"]
            alpha = [tuple(pts[i:i + 4]) for i in range(0, len(pts), 4)]
        else:
            alpha = [(rgb[0][0], 0.0, 0.5, 0.0), (rgb[-1][0], 1.0, 0.5, 0.0)]
        space = obj.get("ColorSpace", "RGB")
    return ([v for p in rgb for v in p], [v for p in alpha for v in p], space)


def orbit_camera(dims, az, el, dist):
    centre = [n / 2.0 for n in dims]       # box [0, n] per axis
    diag = sqrt(sum(n * n for n in dims))
    a, e = radians(az), radians(el)
    d = (cos(e) * sin(a), -cos(e) * cos(a), sin(e))
    eye = [centre[i] + dist * diag * d[i] for i in range(3)]
    return eye, centre


def cell_source(path, dims):
    """A producer of the raw voxels as cell data on [0, N] (origin 0)."""
    import numpy
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonDataModel import vtkImageData
    vox = numpy.fromfile(path, dtype="<u2")
    if vox.size != dims[0] * dims[1] * dims[2]:
        raise SystemExit("pv_render: %s: %d voxels, want %d" %
                         (path, vox.size, dims[0] * dims[1] * dims[2]))
    img = vtkImageData()
    img.SetDimensions(dims[0] + 1, dims[1] + 1, dims[2] + 1)
    img.SetOrigin(0.0, 0.0, 0.0)
    img.SetSpacing(1.0, 1.0, 1.0)
    arr = numpy_to_vtk(vox, deep=1)
    arr.SetName("ImageFile")
    img.GetCellData().SetScalars(arr)
    src = simple.TrivialProducer()
    src.GetClientSideObject().SetOutput(img)
    src.UpdatePipeline()
    return src


def camera_moved(view, eye, centre):
    """How far ParaView's camera is from the one set (it must not move)."""
    cam = view.GetActiveCamera()
    pos, fp = cam.GetPosition(), cam.GetFocalPoint()
    return max(abs(pos[i] - eye[i]) + abs(fp[i] - centre[i])
               for i in range(3))


def volume_info(view):
    """What the renderer really used: mapper class and volume property."""
    info = {"mapper": "none", "unit": "?", "shade": "?", "interp": "?"}
    vols = view.GetRenderer().GetVolumes()
    vols.InitTraversal()
    vol = vols.GetNextVolume()
    if vol is not None and vol.GetMapper() is not None:
        prop = vol.GetProperty()
        info = {"mapper": vol.GetMapper().GetClassName(),
                "unit": "%g" % prop.GetScalarOpacityUnitDistance(),
                "shade": "%d" % prop.GetShade(),
                "interp": prop.GetInterpolationTypeAsString()}
    return info


def main(argv):
    a = parse_args(argv)
    dims = parse_dims(a.dims)
    w, h = parse_image(a.image)

    t0 = time.perf_counter()
    if a.cells:
        reader = cell_source(a.raw, dims)
        field, data = "CELLS", reader.CellData
    else:
        reader = simple.ImageReader(FileNames=[a.raw])
        reader.DataScalarType = "unsigned short"
        reader.DataByteOrder = "LittleEndian"
        reader.NumberOfScalarComponents = 1
        reader.FileDimensionality = 3
        reader.DataExtent = [0, dims[0] - 1, 0, dims[1] - 1, 0, dims[2] - 1]
        reader.DataSpacing = [1.0, 1.0, 1.0]
        reader.DataOrigin = [0.5, 0.5, 0.5]
        reader.UpdatePipeline()
        field, data = "POINTS", reader.PointData
    load_s = time.perf_counter() - t0
    array = data.keys()[0]
    dlo, dhi = data[array].GetRange()
    if a.range:
        lo, hi = (float(x) for x in a.range.split(","))
    else:
        lo, hi = dlo, dhi
    rgb, alpha, space = load_tf(a.tf, lo, hi)

    view = simple.CreateView("RenderView")
    view.ViewSize = [w, h]
    view.OrientationAxesVisibility = 0
    view.UseColorPaletteForBackground = 0
    view.Background = [0.0, 0.0, 0.0]
    view.UseFXAA = 0
    view.UseToneMapping = 0
    view.EnableRayTracing = 0

    disp = simple.Show(reader, view)
    disp.SetRepresentationType("Volume")
    simple.ColorBy(disp, (field, array))
    lut = simple.GetColorTransferFunction(array)
    pwf = simple.GetOpacityTransferFunction(array)
    lut.AutomaticRescaleRangeMode = "Never"
    pwf.AllowDuplicateScalars = 1
    lut.ColorSpace = space
    lut.Discretize = 0
    lut.UseLogScale = 0
    lut.RGBPoints = rgb
    pwf.Points = alpha
    lut.ScalarRangeInitialized = 1
    pwf.ScalarRangeInitialized = 1
    disp.LookupTable = lut
    disp.ScalarOpacityFunction = pwf
    disp.ScalarOpacityUnitDistance = a.unit_distance
    disp.Shade = 0
    disp.VolumeRenderingMode = a.mode
    disp.BlendMode = "Composite"

    eye, centre = orbit_camera(dims, a.azimuth, a.elevation, a.distance)
    simple._DisableFirstRenderCameraReset()
    view.CameraParallelProjection = 0
    view.CameraPosition = eye
    view.CameraFocalPoint = centre
    view.CameraViewUp = [0.0, 0.0, 1.0]
    view.CameraViewAngle = a.view_angle

    rw = view.GetRenderWindow()

    def timed_render():
        t = time.perf_counter()
        simple.Render(view)
        rw.WaitForCompletion()
        return time.perf_counter() - t

    first = timed_render()
    times = [timed_render() for _ in range(max(1, a.repeats))]

    moved = camera_moved(view, eye, centre)
    if moved > 1e-6:
        print("pv_render: warning: ParaView moved the camera by %.3g" % moved,
              file=sys.stderr)
    info = volume_info(view)

    simple.SaveScreenshot(a.out, view, ImageResolution=[w, h],
                          TransparentBackground=0)
    fields = [
        ("frame_s_median", "%.6f" % statistics.median(times)),
        ("first_frame_s", "%.6f" % first),
        ("repeats", "%d" % len(times)),
        ("times", ",".join("%.4f" % t for t in times)),
        ("load_s", "%.3f" % load_s),
        ("data_range", "%g,%g" % (dlo, dhi)),
        ("tf_range", "%g,%g" % (lo, hi)),
        ("mapper", info["mapper"]),
        ("unit_distance", info["unit"]),
        ("shade", info["shade"]),
        ("interpolation", info["interp"]),
        ("mode", a.mode.replace(" ", "_")),
        ("data", field.lower()),
        ("image", "%dx%d" % (w, h)),
        ("view_angle", "%g" % view.CameraViewAngle),
        ("eye", "%.6f,%.6f,%.6f" % tuple(eye)),
    ]
    print("pv_render: " + " ".join("%s=%s" % f for f in fields))
    sys.stdout.flush()
    # Tear down explicitly: left to interpreter exit, the offscreen window
    # dies after its X connection and pvbatch exits 1 (GLXBadContext).
    del rw
    simple.Delete(disp)
    simple.Delete(view)
    simple.Delete(reader)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
