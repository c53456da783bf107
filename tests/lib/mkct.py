#!/usr/bin/env python3
"""mkct.py - writes CT-like and statistical-map test volumes for tests/ct_cli.sh.

Standard library only (pydicom for the DICOM series).  All volumes are
deterministic functions of the voxel position.

  mkct.py phantom OUT X Y Z        int16 LE CT phantom in HU: air -1000, a body
                                   of soft tissue (20..60 HU) with a fat rim
                                   (-100), two lungs (-850) and a bone ring
                                   (700..1300)
  mkct.py offset IN OUT            int16 LE -> uint16 LE, v + 32768 (the same
                                   picture in u16 units)
  mkct.py twelve OUT OUTSCALED X Y Z
                                   12-bit data in uint16 (0..4095) and its
                                   16-bit scaled copy round(v * 65535 / 4095)
  mkct.py nrrd IN OUT TYPE X Y Z MIN MAX
                                   attached raw NRRD of IN's voxels with
                                   'min'/'max' fields
  mkct.py nanmap OUT OUTFILLED X Y Z FILL
                                   float32 LE map (values 1..5 inside a sphere)
                                   with NaN outside it, and the same map with
                                   FILL outside
  mkct.py addinf IN OUT            IN with voxel 0 set to +Inf and voxel 1 to
                                   -Inf (both outside the sphere)
  mkct.py nifti2 IN OUT TYPE X Y Z SX SY SZ [big]
                                   NIfTI-2 (.nii, 540-byte header, data at 544)
                                   of IN's little-endian voxels (TYPE u8, u16,
                                   i16, f32); big: the whole file big-endian
  mkct.py dicom DIR IN X Y Z SX SY SZ SLOPE INTER
                                   a CT series, one file per slice, of IN's
                                   int16 HU voxels stored as (v - INTER) / SLOPE
                                   with RescaleSlope/Intercept
  mkct.py validmean FINE FX FY FZ COARSE CX CY CZ
                                   COARSE (u16) is the rounded mean of the
                                   non-zero (valid) voxels of FINE's 2x2x2 (or
                                   smaller, at odd edges) blocks, 0 where none
                                   are; prints the voxels checked
  mkct.py flipy IN OUT X Y Z       int16 LE volume with its rows (y) reversed,
                                   as dcm2niix writes DICOM rows
  mkct.py u16at FILE INDEX...      prints the u16 voxels of FILE at INDEX...
  mkct.py export IN OUT X Y Z LO HI
                                   IN (int16 or the DICOM's HU) mapped as the
                                   store maps i16 over [LO, HI] (u16 LE)

Exit status 0 on success.
"""
import math
import struct
import sys


def phantom(x, y, z, nx, ny, nz):
    cx, cy, cz = (nx - 1) / 2, (ny - 1) / 2, (nz - 1) / 2
    u, v, w = (x - cx) / (0.45 * nx), (y - cy) / (0.38 * ny), (z - cz) / (0.48 * nz)
    r = u * u + v * v + w * w
    if r > 1:
        return -1000
    if r > 0.8:
        return -100
    for sx in (-0.45, 0.45):
        lu, lv = (u - sx) / 0.3, v / 0.45
        if lu * lu + lv * lv + w * w * 0.6 < 1:
            return -850
    rr = math.sqrt(u * u + v * v)
    if 0.15 < rr < 0.25 and abs(w) < 0.7:
        return 700 + int(600 * (0.25 - rr) / 0.1)
    return 20 + (x * 7 + y * 3 + z * 5) % 41


def write(path, data):
    with open(path, "wb") as f:
        f.write(data)


def main(a):
    cmd = a[0]
    if cmd == "phantom":
        nx, ny, nz = map(int, a[2:5])
        vals = [phantom(x, y, z, nx, ny, nz)
                for z in range(nz) for y in range(ny) for x in range(nx)]
        write(a[1], struct.pack("<%dh" % len(vals), *vals))
    elif cmd == "offset":
        raw = open(a[1], "rb").read()
        n = len(raw) // 2
        vals = struct.unpack("<%dh" % n, raw)
        write(a[2], struct.pack("<%dH" % n, *[v + 32768 for v in vals]))
    elif cmd == "twelve":
        nx, ny, nz = map(int, a[3:6])
        vals = []
        for z in range(nz):
            for y in range(ny):
                for x in range(nx):
                    d = math.sqrt((x - nx / 2) ** 2 + (y - ny / 2) ** 2 + (z - nz / 2) ** 2)
                    v = 4095 * max(0.0, 1 - d / (0.5 * nx)) * (0.6 + 0.4 * math.sin(x / 3))
                    vals.append(min(4095, max(0, int(round(v)))))
        write(a[1], struct.pack("<%dH" % len(vals), *vals))
        write(a[2], struct.pack("<%dH" % len(vals),
                                *[int(math.floor(v * 65535 / 4095 + 0.5)) for v in vals]))
    elif cmd == "nrrd":
        raw = open(a[1], "rb").read()
        t = {"u8": "uchar", "u16": "ushort", "i16": "short"}[a[3]]
        hdr = ("NRRD0004\ntype: %s\ndimension: 3\nsizes: %s %s %s\nencoding: raw\n"
               "endian: little\nmin: %s\nmax: %s\n\n" % (t, a[4], a[5], a[6], a[7], a[8]))
        write(a[2], hdr.encode() + raw)
    elif cmd == "nanmap":
        nx, ny, nz = map(int, a[3:6])
        fill = float(a[6])
        nan, filled = [], []
        r0 = 0.4 * min(nx, ny, nz)
        for z in range(nz):
            for y in range(ny):
                for x in range(nx):
                    d = math.sqrt((x - (nx - 1) / 2) ** 2 + (y - (ny - 1) / 2) ** 2 +
                                  (z - (nz - 1) / 2) ** 2)
                    if d <= r0:
                        v = 1 + 4 * (0.5 + 0.5 * math.cos(d / r0 * 3)) * (0.7 + 0.3 * x / nx)
                        nan.append(v)
                        filled.append(v)
                    else:
                        nan.append(float("nan"))
                        filled.append(fill)
        write(a[1], struct.pack("<%df" % len(nan), *nan))
        write(a[2], struct.pack("<%df" % len(filled), *filled))
    elif cmd == "addinf":
        raw = bytearray(open(a[1], "rb").read())
        raw[0:8] = struct.pack("<2f", float("inf"), float("-inf"))
        write(a[2], bytes(raw))
    elif cmd == "nifti2":
        raw = open(a[1], "rb").read()
        code, bitpix = {"u8": (2, 8), "u16": (512, 16), "i16": (4, 16),
                        "f32": (16, 32)}[a[3]]
        dims = [3, int(a[4]), int(a[5]), int(a[6]), 1, 1, 1, 1]
        pix = [1.0, float(a[7]), float(a[8]), float(a[9]), 1, 1, 1, 1]
        e = ">" if len(a) > 10 and a[10] == "big" else "<"
        if e == ">" and bitpix > 8:
            w = bitpix // 8
            raw = b"".join(raw[i:i + w][::-1] for i in range(0, len(raw), w))
        h = bytearray(540)
        struct.pack_into(e + "i", h, 0, 540)
        h[4:12] = b"n+2\0\r\n\032\n"
        struct.pack_into(e + "hh", h, 12, code, bitpix)
        struct.pack_into(e + "8q", h, 16, *dims)
        struct.pack_into(e + "8d", h, 104, *pix)
        struct.pack_into(e + "q", h, 168, 544)           # vox_offset
        struct.pack_into(e + "dd", h, 176, 1.0, 0.0)     # scl_slope, scl_inter
        struct.pack_into(e + "i", h, 500, 2)             # xyzt_units: mm
        write(a[2], bytes(h) + b"\0\0\0\0" + raw)
    elif cmd == "validmean":
        fx, fy, fz = map(int, a[2:5])
        cx, cy, cz = map(int, a[6:9])
        fine = struct.unpack("<%dH" % (fx * fy * fz), open(a[1], "rb").read())
        coarse = struct.unpack("<%dH" % (cx * cy * cz), open(a[5], "rb").read())
        sx, sy, sz = [int(f > c) for f, c in ((fx, cx), (fy, cy), (fz, cz))]
        bad, mixed = 0, 0
        for k in range(cz):
            for j in range(cy):
                for i in range(cx):
                    vals = []
                    for z in ([2 * k, 2 * k + 1] if sz else [k]):
                        for y in ([2 * j, 2 * j + 1] if sy else [j]):
                            for x in ([2 * i, 2 * i + 1] if sx else [i]):
                                if x < fx and y < fy and z < fz:
                                    vals.append(fine[(z * fy + y) * fx + x])
                    valid = [v for v in vals if v]
                    want = (sum(valid) + len(valid) // 2) // len(valid) if valid else 0
                    mixed += 0 < len(valid) < len(vals)
                    if coarse[(k * cy + j) * cx + i] != want:
                        bad += 1
        if bad or not mixed:
            sys.exit("validmean: %d of %d coarse voxels wrong (%d mixed blocks)"
                     % (bad, cx * cy * cz, mixed))
        print("%d voxels, %d of them over valid and no-data voxels" % (cx * cy * cz, mixed))
    elif cmd == "flipy":
        nx, ny, nz = map(int, a[3:6])
        v = struct.unpack("<%dh" % (nx * ny * nz), open(a[1], "rb").read())
        out = [v[(z * ny + (ny - 1 - y)) * nx + x]
               for z in range(nz) for y in range(ny) for x in range(nx)]
        write(a[2], struct.pack("<%dh" % len(out), *out))
    elif cmd == "u16at":
        raw = open(a[1], "rb").read()
        print(" ".join(str(struct.unpack_from("<H", raw, 2 * int(i))[0]) for i in a[2:]))
    elif cmd == "dicom":
        dicom(a[1:])
    elif cmd == "export":
        raw = open(a[1], "rb").read()
        lo, hi = float(a[6]), float(a[7])
        n = len(raw) // 2
        out = []
        for v in struct.unpack("<%dh" % n, raw):
            t = (v - lo) / (hi - lo) * 65535.0
            out.append(0 if not t > 0 else 65535 if t >= 65535 else int(math.floor(t + 0.5)))
        write(a[2], struct.pack("<%dH" % n, *out))
    else:
        sys.exit("mkct.py: unknown command %r" % cmd)


def dicom(a):
    from pydicom.dataset import Dataset, FileDataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    out, src = a[0], a[1]
    nx, ny, nz = map(int, a[2:5])
    sx, sy, sz = map(float, a[5:8])
    slope, inter = float(a[8]), float(a[9])
    vals = struct.unpack("<%dh" % (nx * ny * nz), open(src, "rb").read())
    study, series, frame = generate_uid(), generate_uid(), generate_uid()
    for k in range(nz):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.2"  # CT Image Storage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = FileDataset(None, {}, file_meta=meta, preamble=b"\0" * 128)
        ds.SOPClassUID = meta.MediaStorageSOPClassUID
        ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
        ds.StudyInstanceUID, ds.SeriesInstanceUID = study, series
        ds.FrameOfReferenceUID = frame
        ds.Modality = "CT"
        ds.PatientName, ds.PatientID = "Phantom^Test", "BW0001"
        ds.StudyDate = ds.SeriesDate = "20260101"
        ds.StudyTime = ds.SeriesTime = ds.AcquisitionTime = "120000"
        ds.SeriesNumber, ds.InstanceNumber = 1, k + 1
        ds.ImagePositionPatient = [0.0, 0.0, k * sz]
        ds.ImageOrientationPatient = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
        ds.SliceThickness = sz
        ds.PixelSpacing = [sy, sx]   # row spacing (y), column spacing (x)
        ds.Rows, ds.Columns = ny, nx
        ds.SamplesPerPixel = 1
        ds.PhotometricInterpretation = "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit = 16, 16, 15
        ds.PixelRepresentation = 1
        ds.RescaleSlope, ds.RescaleIntercept = slope, inter
        ds.RescaleType = "HU"
        sl = vals[k * nx * ny:(k + 1) * nx * ny]
        stored = [int(round((v - inter) / slope)) for v in sl]
        ds.PixelData = struct.pack("<%dh" % len(stored), *stored)
        ds.is_little_endian, ds.is_implicit_VR = True, False
        ds.save_as("%s/slice%d.dcm" % (out, k + 1), write_like_original=False)


if __name__ == "__main__":
    main(sys.argv[1:])
