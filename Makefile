# brickwall - one plain Makefile.  Knobs:
#   make DEBUG=1                  -O0 -g
#   make test SANITIZE=address,undefined   unit tests under ASan+UBSan
#   make WERROR=1                 warnings are errors (CI sets it)
#   make run NP=4 HOSTFILE=hosts  the demo on 4 ranks
#   make BUILD_DIR=build/x        objects and programs under build/x
DEBUG    ?= 0
SANITIZE ?=
WERROR   ?= $(if $(CI),1,0)
NP       ?= 1
HOSTFILE ?=
CC       ?= gcc
BUILD_DIR ?= build

PACKAGES := gcc make pocl-opencl-icd ocl-icd-opencl-dev opencl-headers libopenmpi-dev \
            openmpi-bin libpng-dev libopenexr-dev libcmocka-dev libcjson-dev \
            zlib1g-dev libtiff-dev clinfo libmicrohttpd-dev libsdl2-dev
# What the tests use beyond that (installed by `make test` only): the real
# MRI of mricron-data, Debian's python3 (tests call /usr/bin/python3, never
# the first python3 on PATH), GNU time, headless Chromium with Selenium
# (tests/http_browser.sh), Slurm and munge for a one-node cluster
# (tests/slurm.sh), an X server in memory with screenshots and synthetic
# keys (tests/display.sh: Xvfb, xwd, ImageMagick, xdotool).  tests/deps.sh checks that every
# program and absolute path the tests and scripts use comes from a package
# in these lists (or one every Debian system has).
TEST_PACKAGES := mricron-data python3 time clang libclang-rt-14-dev \
                 chromium chromium-driver python3-selenium slurm-wlm munge \
                 python3-matplotlib python3-pydicom dcm2niix xvfb x11-apps \
                 imagemagick xdotool
# What `make perf` needs beyond PACKAGES: matplotlib for perf/plot.py's
# charts (under /usr/bin/python3; tests/perf_quick.sh checks them too);
# ParaView 5.11's pvbatch with its Python modules, under Xvfb, for
# perf/paraview.sh's point on the speed/accuracy chart (make perf only).
PERF_PACKAGES := python3-matplotlib paraview python3-paraview xvfb

ifeq ($(SANITIZE),)
BUILD    := $(BUILD_DIR)
else
BUILD    := $(BUILD_DIR)/san
endif

WARN     := -Wall -Wextra -Wpedantic -Wshadow -Wstrict-prototypes \
            -Wmissing-prototypes -Wvla
ifeq ($(WERROR),1)
WARN     += -Werror
endif
ifeq ($(DEBUG),1)
OPT      := -O0 -g
else
OPT      := -O3 -g
endif
ifneq ($(SANITIZE),)
OPT      += -fsanitize=$(SANITIZE) -fno-omit-frame-pointer -fno-sanitize-recover=all
endif

CFLAGS   += -std=c11 $(OPT) $(WARN) -D_DEFAULT_SOURCE -D_FILE_OFFSET_BITS=64 \
            -Isrc -Ipreprocess -Ikernels -I$(BUILD)/gen -MMD -MP \
            -DCL_TARGET_OPENCL_VERSION=120 -I/usr/include/OpenEXR
LDLIBS   := -lOpenCL -lpng -lOpenEXRCore-3_1 -lcjson -ltiff -lz -lm -lpthread -lmicrohttpd
# Evaluated lazily so that a fresh machine can install MPI first.
MPI_CFLAGS = $(shell mpicc --showme:compile 2>/dev/null)
MPI_LIBS   = $(shell mpicc --showme:link 2>/dev/null)

LIB_SRC  := $(filter-out %_main.c src/render_%.c src/dist.c src/display.c,$(wildcard src/*.c preprocess/*.c))
LIB_OBJ  := $(LIB_SRC:%.c=$(BUILD)/obj/%.o) $(BUILD)/obj/gen/kernel_src.o \
            $(BUILD)/obj/gen/http_page.o
LIB      := $(BUILD)/libbrickwall.a
TOOLS    := $(BUILD)/brickwall-prep $(BUILD)/brickwall-info \
            $(BUILD)/brickwall-compare $(BUILD)/brickwall-ref \
            $(BUILD)/brickwall-render
TEST_SRC := $(wildcard tests/test_*.c)
TESTS    := $(TEST_SRC:tests/%.c=$(BUILD)/tests/%) $(patsubst tests/%.c,$(BUILD)/tests/%,$(wildcard tests/mpi_*.c))

.PHONY: all deps test-deps perf-deps run test perf fuzz clean
.SECONDARY:
all: deps $(TOOLS) $(TESTS) $(BUILD)/tests/malloc_count.so

# Checks the system packages; as root installs what is missing.
deps:
	@PKGS="$(PACKAGES)" sh tools/install.sh
test-deps: deps
	@PKGS="$(TEST_PACKAGES)" sh tools/install.sh
perf-deps: deps
	@PKGS="$(PERF_PACKAGES)" sh tools/install.sh

$(LIB): $(LIB_OBJ)
	@mkdir -p $(dir $@)
	$(AR) rcs $@ $^

$(BUILD)/obj/%.o: %.c | deps
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -c $< -o $@

# The kernel source is embedded so the binaries run from anywhere.
$(BUILD)/gen/kernel_src.c: kernels/shared.h kernels/render.cl tools/embed.sh
	@mkdir -p $(dir $@)
	sh tools/embed.sh bw_kernel_src kernels/shared.h kernels/render.cl > $@
$(BUILD)/obj/gen/kernel_src.o: $(BUILD)/gen/kernel_src.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -Wno-overlength-strings -c $< -o $@
# So is the control room's page (brickwall-render --http).
$(BUILD)/gen/http_page.c: web/index.html tools/embed.sh
	@mkdir -p $(dir $@)
	sh tools/embed.sh bw_http_page web/index.html > $@
$(BUILD)/obj/gen/http_page.o: $(BUILD)/gen/http_page.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -Wno-overlength-strings -c $< -o $@

$(BUILD)/brickwall-prep: $(BUILD)/obj/preprocess/prep_main.o $(LIB)
	$(CC) $(CFLAGS) $^ -o $@ $(LDLIBS)
$(BUILD)/brickwall-%: $(BUILD)/obj/src/%_main.o $(LIB)
	$(CC) $(CFLAGS) $^ -o $@ $(LDLIBS)

# The renderer is the one program that links MPI (src/dist.c is its box)
# and SDL2 (src/display.c, its windows on the wall with --display).
SDL_CFLAGS = $(shell sdl2-config --cflags 2>/dev/null)
SDL_LIBS   = $(shell sdl2-config --libs 2>/dev/null)
# Its own files, src/render_*.c (render_job.h), are not in the library.
RENDER_OBJ = $(patsubst src/%.c,$(BUILD)/obj/src/%.o,$(wildcard src/render_*.c))
$(BUILD)/obj/src/dist.o: CFLAGS += $(MPI_CFLAGS)
$(BUILD)/obj/src/display.o: CFLAGS += $(SDL_CFLAGS)
$(BUILD)/brickwall-render: $(RENDER_OBJ) $(BUILD)/obj/src/dist.o \
                           $(BUILD)/obj/src/display.o $(LIB)
	$(CC) $(CFLAGS) $^ -o $@ $(LDLIBS) $(MPI_LIBS) $(SDL_LIBS)

# The ceiling probe for perf/render.sh: vectorised for this CPU.
$(BUILD)/perf/raymarch: perf/raymarch.c $(LIB) | deps
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -O3 -march=native -fno-math-errno $< $(LIB) -o $@ $(LDLIBS)
# The probes of perf/model.sh: disk, upload and sample counts; MPI Gets.
$(BUILD)/perf/model_probe: perf/model_probe.c $(LIB) | deps
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $< $(LIB) -o $@ $(LDLIBS)
$(BUILD)/perf/mpi_bw: perf/mpi_bw.c $(BUILD)/obj/src/dist.o $(LIB) | deps
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(MPI_CFLAGS) $< $(BUILD)/obj/src/dist.o $(LIB) -o $@ $(LDLIBS) $(MPI_LIBS)

# MPI test programs (run by tests/mpi.sh under mpirun, not as unit tests).
$(BUILD)/tests/mpi_%: tests/mpi_%.c $(BUILD)/obj/src/dist.o $(LIB) | deps
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $(MPI_CFLAGS) $< $(BUILD)/obj/src/dist.o $(LIB) -o $@ $(LDLIBS) $(MPI_LIBS)

# The allocation counter tests/steady_alloc.sh preloads.
$(BUILD)/tests/malloc_count.so: tests/lib/malloc_count.c | deps
	@mkdir -p $(dir $@)
	$(CC) -std=c11 -O2 -g $(WARN) -shared -fPIC $< -o $@ -ldl

$(BUILD)/tests/%: tests/%.c $(LIB) | deps
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) $< $(LIB) -o $@ $(LDLIBS) -lcmocka

# The whole suite: unit tests (cmocka), then the tool and MPI scripts.
# With SANITIZE set, the unit tests only (under the sanitizers).
test: all test-deps
	@BUILD=$(BUILD) SANITIZE=$(SANITIZE) UNIT_ONLY=$(if $(SANITIZE),1,0) sh tests/run.sh

run: all
	@NP=$(NP) HOSTFILE=$(HOSTFILE) BUILD=$(BUILD) sh tools/demo.sh

# Every charted benchmark (CSV under perf/results/; perf/study.sh runs
# perf/paraview.sh for ParaView's point on the speed/accuracy chart when
# pvbatch exists; render.sh's 1 MP ParaView table runs by name), then the
# charts.  Each script also
# runs alone, and with QUICK=1 in seconds (tests/perf_quick.sh).  The long
# ones (perf/big.sh, perf/soak.sh, perf/outofcore.sh) run by name only.
# Each goes through tools/timed.sh: perf/results/perf_times.csv keeps how
# long it took (the whole must stay under 30 minutes on the 2-core VM).
perf: all perf-deps $(BUILD)/perf/raymarch $(BUILD)/perf/model_probe $(BUILD)/perf/mpi_bw
	rm -f perf/results/perf_times.csv
	BUILD=$(BUILD) sh tools/timed.sh prep sh perf/prep.sh
	BUILD=$(BUILD) RENDER_PARAVIEW=0 sh tools/timed.sh render sh perf/render.sh
	BUILD=$(BUILD) sh tools/timed.sh scale sh perf/scale.sh
	BUILD=$(BUILD) sh tools/timed.sh lod sh perf/lod.sh
	BUILD=$(BUILD) sh tools/timed.sh study sh perf/study.sh
	BUILD=$(BUILD) sh tools/timed.sh model sh perf/model.sh
	sh tools/timed.sh plot /usr/bin/python3 perf/plot.py

# Fuzzing (tests/fuzz/): one libFuzzer harness per parser, built by clang
# under ASan+UBSan from the parsers' own sources (not the gcc library), into
# $(BUILD_DIR)/fuzz.  `make test` builds them and tests/fuzz.sh replays the
# regression inputs and runs each 3 s; `make fuzz FUZZ_S=600` runs each
# FUZZ_S seconds (FUZZ_TARGETS picks some, FUZZ_JOBS runs that many at once).
FUZZ_CC      ?= clang
FUZZ_S       ?= 600
FUZZ_JOBS    ?= 1
FUZZ_ALL     := nrrd nifti raw tiff store tf wall camera path control
FUZZ_TARGETS ?= $(FUZZ_ALL)
FUZZ_DIR     := $(BUILD_DIR)/fuzz
FUZZ_CFLAGS  := -std=c11 -g -O1 -fsanitize=fuzzer,address,undefined \
                -fno-sanitize-recover=all -fno-omit-frame-pointer $(WARN) \
                -D_DEFAULT_SOURCE -D_FILE_OFFSET_BITS=64 -Isrc -Ipreprocess -MMD -MP
FUZZ_LIBS    := -lcjson -ltiff -lz -lm -lpthread
FUZZ_BINS    := $(FUZZ_ALL:%=$(FUZZ_DIR)/fuzz_%)
FO           := $(FUZZ_DIR)/obj
FUZZ_COMMON  := $(FO)/tests/fuzz/fuzz_common.o $(FO)/src/bw.o
FUZZ_VOL_OBJ := $(patsubst %,$(FO)/preprocess/%.o,volume nrrd nifti tiff dicom synthetic) \
                $(FO)/src/args.o $(FO)/tests/fuzz/fuzz_volume.o $(FUZZ_COMMON)
FUZZ_JSON_OBJ := $(FO)/src/json.o $(FUZZ_COMMON)
$(FUZZ_DIR)/fuzz_nrrd $(FUZZ_DIR)/fuzz_nifti $(FUZZ_DIR)/fuzz_raw $(FUZZ_DIR)/fuzz_tiff: $(FUZZ_VOL_OBJ)
$(FUZZ_DIR)/fuzz_store: $(FO)/src/store.o $(FO)/src/octree.o $(FO)/src/crc32c.o $(FUZZ_COMMON)
$(FUZZ_DIR)/fuzz_tf: $(FO)/src/tf.o $(FUZZ_JSON_OBJ)
$(FUZZ_DIR)/fuzz_wall: $(FO)/src/wall.o $(FUZZ_JSON_OBJ)
$(FUZZ_DIR)/fuzz_camera: $(FO)/src/camera.o $(FUZZ_JSON_OBJ)
$(FUZZ_DIR)/fuzz_path: $(FO)/src/path.o $(FO)/src/camera.o $(FUZZ_JSON_OBJ)
$(FUZZ_DIR)/fuzz_control: $(FO)/src/control.o $(FO)/src/camera.o $(FO)/src/tf.o $(FUZZ_JSON_OBJ)
$(FUZZ_DIR)/fuzz_%: $(FO)/tests/fuzz/fuzz_%.o
	$(FUZZ_CC) $(FUZZ_CFLAGS) $^ -o $@ $(FUZZ_LIBS)
$(FO)/%.o: %.c | test-deps
	@mkdir -p $(dir $@)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -c $< -o $@

# The fuzzers are part of `make test` (not of the sanitizer-only unit run).
test: $(if $(SANITIZE),,$(FUZZ_BINS))
fuzz: $(FUZZ_BINS)
	@FUZZ_DIR=$(FUZZ_DIR) FUZZ_S=$(FUZZ_S) FUZZ_JOBS=$(FUZZ_JOBS) \
	    FUZZ_TARGETS="$(FUZZ_TARGETS)" sh tests/fuzz.sh --long

clean:
	rm -rf build out

-include $(shell find build -name '*.d' 2>/dev/null)
