#!/bin/sh
# tests/fuzz/mkseeds.sh - (re)writes the seed corpora tests/fuzz/seeds/<target>/
# from scratch: text seeds here, binary ones with seedgen.c (libtiff, zlib)
# and stores made by $BUILD/brickwall-prep.  Run by hand from the repository
# root after `make`; the seeds are committed, so the tests never run this.
set -e
BUILD=${BUILD:-build}
S=tests/fuzz/seeds
T=$(mktemp -d /tmp/bw_seeds_XXXXXX)
trap 'rm -rf "$T"' EXIT
cc -std=c11 -O1 tests/fuzz/seedgen.c -o "$T/seedgen" -ltiff -lz
G="$T/seedgen"
rm -rf "$S"
for t in nrrd nifti raw tiff store tf wall camera path control; do mkdir -p "$S/$t"; done

# ---- NRRD: attached raw, gzip, detached (naming itself), skips, 4-D ----
printf 'NRRD0004\ntype: uchar\ndimension: 3\nsizes: 3 2 2\nencoding: raw\nspacings: 0.5 1 2\n\n' > "$S/nrrd/u8_raw"
printf 'abcdefghijkl' >> "$S/nrrd/u8_raw"
printf 'NRRD0005\n# comment\ntype: short\ndimension: 4\nsizes: 1 2 2 2\nendian: big\nencoding: raw\nspace directions: none (1,0,0) (0,2,0) (0,0,3)\nkinds: list domain domain domain\nk:=v\n\n' > "$S/nrrd/i16_4d_dirs"
printf '\001\002\003\004\005\006\007\010\011\012\013\014\015\016\017\020' >> "$S/nrrd/i16_4d_dirs"
printf 'NRRD0004\ntype: float\ndimension: 3\nsizes: 2 1 2\nendian: little\nencoding: raw\ndata file: in.nrrd\nbyte skip: -1\n\n' > "$S/nrrd/f32_detached_self"
printf '\0\0\200?\0\0\0@\0\0@@\0\0\200@' >> "$S/nrrd/f32_detached_self"
printf 'NRRD0004\ntype: ushort\ndimension: 3\nsizes: 2 2 1\nendian: little\nencoding: raw\ndata file: in.nrrd\nline skip: 10\nbyte skip: 2\n\n' > "$S/nrrd/u16_lineskip"
printf 'xx\001\000\002\000\003\000\004\000' >> "$S/nrrd/u16_lineskip"
printf 'NRRD0004\ntype: ushort\ndimension: 3\nsizes: 2 2 2\nendian: little\nencoding: gzip\nbyte skip: 2\n\n' > "$S/nrrd/u16_gzip"
printf 'zz\001\000\002\000\003\000\004\000\005\000\006\000\007\000\010\000' > "$T/raw16"
"$G" gzip "$T/raw16" "$T/raw16.gz"
cat "$T/raw16.gz" >> "$S/nrrd/u16_gzip"

# ---- NIfTI: u8, i16 big-endian with scl, f32, u16, gzip ----
"$G" nifti "$S/nifti/u8.nii" 2 0 0
"$G" nifti "$S/nifti/i16_big_scl.nii" 4 1 0
"$G" nifti "$S/nifti/f32.nii" 16 0 0
"$G" nifti "$S/nifti/u16_gz.nii" 512 0 1
# NIfTI-2 (tests/lib/mkct.py): f32 with a NaN and a -Inf, u16 big-endian
/usr/bin/python3 -c "import struct; open('$T/f32x3', 'wb').write(struct.pack('<12f', 1, 2, float('nan'), 4, 5, 6, float('-inf'), 8, 9, 10, 11, 12))"
/usr/bin/python3 tests/lib/mkct.py nifti2 "$T/f32x3" "$S/nifti/nifti2_f32_nan.nii" f32 3 2 2 1 1 2
printf '\001\000\002\000\003\000\004\000\005\000\006\000\007\000\010\000\011\000\012\000\013\000\014\000' > "$T/u16x3"
/usr/bin/python3 tests/lib/mkct.py nifti2 "$T/u16x3" "$S/nifti/nifti2_u16_big.nii" u16 3 2 2 0.5 1 1 big

# ---- raw: dims, type, endian, spacing, range lines, then the voxels ----
printf '2,2,2\nu8\n\n\n\n01234567' > "$S/raw/u8"
printf '2,1,2\ni16\nbig\n0.5,1,2\n-100,100\n\001\002\003\004\005\006\007\010' > "$S/raw/i16_big_range"
printf '1,2,1\nf32\nlittle\n1,1,1\n\n\0\0\200?\0\0\0@' > "$S/raw/f32"
printf '2,2,1\nuint16\n\n\n\n\001\000\002\000\003\000\004\000' > "$S/raw/u16"

# ---- TIFF: strips, tiles, multi-page, 16-bit signed, float, ImageJ ----
"$G" tiff "$S/tiff/u8_strips.tif" 5 4 1 8 1 0 1
"$G" tiff "$S/tiff/u16_deflate_3pages.tif" 4 3 3 16 1 0 8
"$G" tiff "$S/tiff/i16_tiles.tif" 20 18 2 16 2 16 1
"$G" tiff "$S/tiff/f32_lzw.tif" 3 3 2 32 3 0 5
"$G" tiff "$S/tiff/u8_imagej.tif" 4 4 2 8 1 0 1 'ImageJ=1.54f
images=2
slices=2
unit=micron
spacing=2.5
'

# ---- colour TIFF (tests/lib/mktiff.py): RGB Deflate, RGBA big-endian ----
/usr/bin/python3 tests/lib/mktiff.py stack "$S/tiff/rgb8_deflate_2pages.tif" 5 4 2 rgb8 1 deflate little 2 "$T/x.raw"
/usr/bin/python3 tests/lib/mktiff.py stack "$S/tiff/rgba8_3pages.tif" 3 3 3 rgba8 2 none big 3 "$T/x.raw"

# ---- store: small stores packed as fuzz_store reads them ----
"$BUILD/brickwall-prep" --synthetic gradient:5 --brick 4 --shards 2 --replicated 0 -o "$T/a.store" --quiet > /dev/null
"$G" store "$T/a.store" "$S/store/gradient5_b4_s2"
"$BUILD/brickwall-prep" --synthetic demo:9,7,5 --brick 4 --shards 3 --replicated 300 -o "$T/b.store" --quiet > /dev/null
"$G" store "$T/b.store" "$S/store/demo975_b4_s3"
printf 'abcdefghijklmnopqr' > "$T/c.raw"
"$BUILD/brickwall-prep" "$T/c.raw" --dims 3,3,2 --type u8 --brick 2 -o "$T/c.store" --quiet > /dev/null
"$G" store "$T/c.store" "$S/store/u8_332_b2_replicated"

/usr/bin/python3 tests/lib/mktiff.py stack "$T/rgb/" 7 5 4 rgb8 3 none little 5 "$T/x.raw"
"$BUILD/brickwall-prep" "$T/rgb" --brick 4 --shards 2 -o "$T/d.store" --quiet > /dev/null
"$G" store "$T/d.store" "$S/store/rgb8_754_b4_s2"

# ---- JSON: transfer functions, walls, cameras, paths ----
cp tests/data/paraview_tf.json "$S/tf/paraview.json"
cp tests/data/tf_constant.json "$S/tf/constant.json"
printf '{"Name":"hsv","ColorSpace":"HSV","RGBPoints":[0,1,0,0, 0.5,0,1,0, 1,0,0,1],"Points":[0,0,0.5,0, 0.5,0.5,0.3,0.5, 1,1,0.5,1]}' > "$S/tf/hsv_sharp.json"
printf '[{"ColorSpace":"Diverging","RGBPoints":[-1,0.23,0.3,0.75, 1,0.7,0.01,0.15]}]' > "$S/tf/diverging_noalpha.json"
printf '{"ColorSpace":"Lab","RGBPoints":[0,0,0,0, 0,1,1,1, 10,0.5,0.2,0.9],"Points":[0,0,0.5,0, 10,1,0.5,0],"UseLogScale":false}' > "$S/tf/lab_repeated.json"
cp tests/data/wall_small.json "$S/wall/small.json"
cp tests/data/wall_mm.json "$S/wall/mm.json"
cp tests/data/wall_displays.json "$S/wall/displays.json"
printf '{"tiles":[11,5],"tile_px":[1600,1200],"mullion_px":[12,20],"view_angle":40,"name":"x","comment":"y"}' > "$S/wall/px.json"
printf '{"tiles":[3,2],"tile_px":[64,48],"displays":[{"tile":[2,1],"host":"node3","display":":0.1","window":[-20,7]},{"tile":[0,0],"display":"wallhost:12"}]}' > "$S/wall/hosts.json"
cp tests/data/cam.json "$S/camera/cam.json"
printf 'orbit:azimuth=30,elevation=20,distance=2,view_angle=45' > "$S/camera/orbit"
printf 'orbit:elevation=90' > "$S/camera/orbit_pole"
printf '{"position":[0,-5,0],"focal_point":[0,0,0],"view_up":[0,0,1],"view_angle":30,"parallel_projection":false,"parallel_scale":1}' > "$S/camera/explicit.json"
cp tests/data/path_orbit.json "$S/path/orbit.json"
cp tests/data/path_flythrough.json "$S/path/flythrough.json"
printf '{"keyframes":[{"time":0,"position":[0,-3,0],"focal_point":[0,0,0],"view_up":[0,0,1]},{"time":0.5,"position":[0,-3,0],"focal_point":[0,0,0],"view_up":[0,0,1]},{"time":1,"position":[3,0,1],"focal_point":[0,0,0.5],"view_up":[0,0.2,1]}]}' > "$S/path/still.json"

# ---- control: one seed per command ----
c=0
while IFS= read -r line; do
  c=$((c + 1))
  printf '%s' "$line" > "$S/control/cmd$c"
done <<'LINES'
{"camera":{"position":[1,2,3],"focal_point":[0,0,0],"view_up":[0,0,1],"view_angle":35}}
{"orbit":{"azimuth":10,"elevation":-5}}
{"zoom":1.5}
{"pan":[10,-20.5]}
{"tf":{"Name":"t\u00e9","ColorSpace":"HSV","RGBPoints":[0,0,0,0,1,1,1,1],"Points":[0,0,0.5,0,1,1,0.5,0]}}
{"tf":[{"RGBPoints":[0,0,0,0,1,1,1,1]}]}
{"sampling":2}
{"lod_error":0.5}
{"snapshot":"shot_01.a-b"}
{"record":"/tmp/path \"x\".json"}
{"record":null}
{"stats":true}
{"quit":true}
{"clip":{"box":[0,0,0,1,1,1],"planes":[[1,0,0,-0.5],[0,1,1,0]]}}
{"clip":{"box":null,"planes":null}}
LINES
printf '{"zoom":2}\r\n{"stats":true}\n\n{"quit":true}' > "$S/control/lines"
