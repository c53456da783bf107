/*
 * brickwall-prep - turns a volume into a brick store.
 *
 *   brickwall-prep INPUT -o STORE [options]
 *   brickwall-prep --synthetic NAME:N -o STORE [options]
 *
 * main(): parse, run the job (prep.c), report.
 */
#define _POSIX_C_SOURCE 200809L
#include "args.h"
#include "prep.h"
#include "store.h"

#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

static volatile int interrupted;
static void on_signal(int sig) { interrupted = sig; }

struct args {
    struct vol_opts vol;
    const char *out;
    int brick, shards, force, progress;
    size_t mem, replicated_max;
};

static void usage(FILE *f)
{
    fprintf(f,
        "usage: brickwall-prep INPUT -o STORE [options]\n"
        "       brickwall-prep --synthetic NAME:N|NAME:X,Y,Z -o STORE [options]\n"
        "Turns a volume into a multi-resolution brick store (a directory).\n"
        "Inputs: raw (needs --dims and --type), .nrrd/.nhdr (raw or gzip),\n"
        "        .nii/.nii.gz (NIfTI-1 or -2), .tif/.tiff (a multi-page file or a\n"
        "        folder of slices), a folder of DICOM slices (converted with\n"
        "        dcm2niix), or --synthetic gradient|marschner-lobb|demo|ramp.\n"
        "  -o, --output STORE      store directory to create (required)\n"
        "  --dims X,Y,Z            raw input: voxels per axis\n"
        "  --type T                raw input: u8, u16, i16 or f32\n"
        "  --endian E              raw input: little (default) or big\n"
        "  --spacing A,B,C         voxel size (default: the file's, else 1,1,1)\n"
        "  --range LO,HI           the valid range of the input's values, mapped to\n"
        "                          stored 0 and 65535 (255 for u8); values outside\n"
        "                          are clamped (default: i16/f32 the input's min and\n"
        "                          max, u8/u16 kept as they are; NRRD min/max\n"
        "                          fields declare it too).  12-bit data in 16 bits:\n"
        "                          --range 0,4095\n"
        "  --brick B               voxels per brick edge (default 64; 32, 64,\n"
        "                          128, 256 are the usual; any of 2..1024)\n"
        "  --shards S              shard files for the finer levels (default 1)\n"
        "  --mem SIZE              memory budget, e.g. 512M, 2G (default 1G)\n"
        "  --replicated SIZE       budget of the replicated coarse part (default 4M)\n"
        "  --force                 replace STORE if it exists\n"
        "  --progress / --quiet    force / suppress the progress bar (default: on a tty)\n"
        "  -h, --help              this text\n");
}

static int parse_args(int argc, char **argv, struct args *a)
{
    enum { O_DIMS = 256, O_TYPE, O_ENDIAN, O_SPACING, O_RANGE, O_BRICK, O_SHARDS,
           O_MEM, O_REPL, O_FORCE, O_SYN, O_PROGRESS, O_QUIET };
    static const struct option opts[] = {
        {"output", required_argument, 0, 'o'}, {"dims", required_argument, 0, O_DIMS},
        {"type", required_argument, 0, O_TYPE}, {"endian", required_argument, 0, O_ENDIAN},
        {"spacing", required_argument, 0, O_SPACING}, {"range", required_argument, 0, O_RANGE},
        {"brick", required_argument, 0, O_BRICK}, {"shards", required_argument, 0, O_SHARDS},
        {"mem", required_argument, 0, O_MEM}, {"replicated", required_argument, 0, O_REPL},
        {"force", no_argument, 0, O_FORCE}, {"synthetic", required_argument, 0, O_SYN},
        {"progress", no_argument, 0, O_PROGRESS}, {"quiet", no_argument, 0, O_QUIET},
        {"help", no_argument, 0, 'h'}, {0, 0, 0, 0}};
    memset(a, 0, sizeof *a);
    a->brick = 64;
    a->shards = 1;
    a->mem = (size_t)1 << 30;
    a->replicated_max = STORE_REPLICATED_MAX;
    a->progress = isatty(2);
    int c;
    long v;
    opterr = 0;
    while ((c = getopt_long(argc, argv, "o:h", opts, NULL)) != -1) {
        switch (c) {
        case 'o': a->out = optarg; break;
        case O_DIMS: case O_TYPE: case O_ENDIAN: case O_SPACING: case O_RANGE: {
            static const char *const raw_opt[] = {"dims", "type", "endian",
                                                  "spacing", "range"};
            if (vol_opts_set(&a->vol, raw_opt[c - O_DIMS], optarg) < 0)
                return -BW_EARG;
            break;
        }
        case O_BRICK:
            if (args_int(optarg, 2, 1024, &v) < 0)
                return bw_error(BW_EARG, "--brick: bad value '%s' (2..1024)", optarg);
            a->brick = (int)v;
            break;
        case O_SHARDS:
            if (args_int(optarg, 1, 65536, &v) < 0)
                return bw_error(BW_EARG, "--shards: bad value '%s' (1..65536)", optarg);
            a->shards = (int)v;
            break;
        case O_MEM:
            if (args_size(optarg, &a->mem) < 0 || a->mem == 0)
                return bw_error(BW_EARG, "--mem: bad value '%s' (e.g. 512M, 2G)", optarg);
            break;
        case O_REPL:
            if (args_size(optarg, &a->replicated_max) < 0)
                return bw_error(BW_EARG, "--replicated: bad value '%s' (e.g. 4M)", optarg);
            if (a->replicated_max == 0)
                a->replicated_max = 1;   /* 0 = the root level only (prep.h: 0 = default) */
            break;
        case O_FORCE: a->force = 1; break;
        case O_SYN: a->vol.synthetic = optarg; break;
        case O_PROGRESS: a->progress = 1; break;
        case O_QUIET: a->progress = 0; break;
        case 'h': usage(stdout); exit(0);
        default:
            return bw_error(BW_EARG, "unknown or incomplete option '%s' (see --help)",
                            argv[optind - 1]);
        }
    }
    if (optind < argc)
        a->vol.path = argv[optind++];
    if (optind < argc)
        return bw_error(BW_EARG, "unexpected argument '%s'", argv[optind]);
    if (!a->vol.path == !a->vol.synthetic)
        return bw_error(BW_EARG, "give exactly one of INPUT or --synthetic (see --help)");
    if (!a->out)
        return bw_error(BW_EARG, "-o STORE is required");
    return 0;
}

static double peak_rss_mib(void)
{
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return (double)ru.ru_maxrss / 1024.0;
}

int main(int argc, char **argv)
{
    struct args a;
    int rc = parse_args(argc, argv, &a);
    if (rc < 0) {
        fprintf(stderr, "brickwall-prep: %s\n", bw_errmsg());
        return 1;
    }
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    char cmd[4096] = "";
    for (int i = 0; i < argc; i++) {
        strncat(cmd, argv[i], sizeof cmd - strlen(cmd) - 2);
        if (i + 1 < argc)
            strncat(cmd, " ", sizeof cmd - strlen(cmd) - 1);
    }
    struct prep_opts po = {a.vol, a.out, a.brick, a.shards, a.mem, a.replicated_max,
                           a.force, a.progress, cmd, &interrupted};
    struct prep_result r;
    if ((rc = prep_store(&po, &r)) < 0) {
        fprintf(stderr, "brickwall-prep: %s\n", bw_errmsg());
        return 1;
    }
    if (r.clamped > 0)
        fprintf(stderr, "brickwall-prep: warning: %s: %lld voxels outside the declared "
                "range [%g, %g] were clamped to it\n", a.vol.path ? a.vol.path : a.out,
                (long long)r.clamped, r.map_lo, r.map_hi);
    if (r.inf_count > 0)
        fprintf(stderr, "brickwall-prep: warning: %s: %lld voxels are +-Inf, stored at "
                "the ends of the value range [%g, %g]\n", a.vol.path ? a.vol.path : a.out,
                (long long)r.inf_count, r.nodata ? r.map_lo + (r.map_hi - r.map_lo) / 65535.0
                : r.map_lo, r.map_hi);
    if (r.nodata)
        printf("%s: %lld NaN voxels stored as no data (stored 0, transparent)\n", a.out,
               (long long)r.nan_count);
    printf("%s: %lldx%lldx%lld %s (%s input), brick %d, %d levels, %lld bricks, "
           "%.1f MB in %.2f s (%.1f MB/s in), peak RSS %.1f MiB\n",
           a.out, (long long)r.dims[0], (long long)r.dims[1], (long long)r.dims[2],
           r.stored_type, r.input_type, a.brick, r.levels, (long long)r.bricks,
           (double)r.store_bytes / 1e6, r.seconds,
           r.seconds > 0 ? (double)r.input_bytes / r.seconds / 1e6 : 0.0, peak_rss_mib());
    return 0;
}
