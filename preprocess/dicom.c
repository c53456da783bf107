/*
 * dicom.c - a folder of DICOM slices, read through dcm2niix.
 *
 * DICOM is not parsed here: the field's converter, dcm2niix (Debian package
 * dcm2niix), turns the series into one uncompressed NIfTI in a private
 * temporary directory ($TMPDIR or /tmp, "brickwall-dicom-XXXXXX"), which
 * nifti.c then describes like any .nii -- spacing from pixdim, the HU
 * rescale (RescaleSlope/Intercept) from scl_slope/scl_inter.  The voxels
 * are streamed from that file; the directory is removed by
 * vol__dicom_cleanup() when the volume is closed (or the open fails).
 * dcm2niix writes rows bottom-up (NIfTI's orientation), so the store's y
 * runs opposite to the DICOM rows, as in every NIfTI made from them.
 *
 * A folder is taken for DICOM when one of its first regular files has the
 * DICOM preamble ("DICM" at byte 128).  dcm2niix's own output goes to
 * dcm2niix.log in the temporary directory; on failure its last line is
 * quoted in the message.
 */
#define _POSIX_C_SOURCE 200809L
#include "readers.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

extern char **environ;

#define SNIFF_FILES 16      /* how many of a folder's files are looked at */

static int is_dicom_file(const char *path)
{
    unsigned char b[132];
    FILE *f = fopen(path, "rb");
    size_t n;
    if (f == NULL)
        return 0;
    n = fread(b, 1, sizeof b, f);
    fclose(f);
    return n == sizeof b && memcmp(b + 128, "DICM", 4) == 0;
}

int vol__dicom_sniff(const char *path)
{
    struct stat st;
    DIR *d;
    struct dirent *e;
    int seen = 0, found = 0;
    char p[VOL_PATH_MAX];

    if (stat(path, &st) != 0 || !S_ISDIR(st.st_mode) || (d = opendir(path)) == NULL)
        return 0;
    while (!found && seen < SNIFF_FILES && (e = readdir(d)) != NULL) {
        if (e->d_name[0] == '.')
            continue;
        if (snprintf(p, sizeof p, "%s/%s", path, e->d_name) >= (int)sizeof p ||
            stat(p, &st) != 0 || !S_ISREG(st.st_mode))
            continue;
        seen++;
        found = is_dicom_file(p);
    }
    closedir(d);
    return found;
}

void vol__dicom_cleanup(const char *tmpdir)
{
    DIR *d;
    struct dirent *e;
    char p[VOL_PATH_MAX];

    if (tmpdir == NULL || tmpdir[0] == '\0' || (d = opendir(tmpdir)) == NULL)
        return;
    while ((e = readdir(d)) != NULL) {
        if (strcmp(e->d_name, ".") == 0 || strcmp(e->d_name, "..") == 0)
            continue;
        if (snprintf(p, sizeof p, "%s/%s", tmpdir, e->d_name) < (int)sizeof p)
            unlink(p);
    }
    closedir(d);
    rmdir(tmpdir);
}

/* The last non-empty line of the log at path (for a failure message). */
static void last_line(const char *path, char *out, size_t n)
{
    char line[512];
    FILE *f = fopen(path, "r");
    out[0] = '\0';
    if (f == NULL)
        return;
    while (fgets(line, sizeof line, f) != NULL) {
        size_t k = strcspn(line, "\r\n");
        line[k] = '\0';
        if (k > 0)
            snprintf(out, n, "%.300s", line);
    }
    fclose(f);
}

/* Runs dcm2niix on folder into tmp, its output into tmp/dcm2niix.log. */
static int run_dcm2niix(const char *folder, const char *tmp, const char *log)
{
    char *argv[] = {"dcm2niix", "-z", "n", "-b", "n", "-f", "volume", "-o", (char *)tmp,
                    (char *)folder, NULL};
    posix_spawn_file_actions_t fa;
    pid_t pid;
    int rc, status;

    if ((rc = posix_spawn_file_actions_init(&fa)) != 0)
        return bw_error(BW_ENOMEM, "%s: cannot start dcm2niix: %s", folder, strerror(rc));
    posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_addopen(&fa, 1, log, O_WRONLY | O_CREAT | O_TRUNC, 0600);
    posix_spawn_file_actions_adddup2(&fa, 1, 2);
    rc = posix_spawnp(&pid, "dcm2niix", &fa, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    if (rc == ENOENT)
        return bw_error(BW_EIO, "%s: a folder of DICOM slices needs dcm2niix to "
                        "convert it, which is not installed (apt-get install dcm2niix)",
                        folder);
    if (rc != 0)
        return bw_error(BW_EIO, "%s: cannot start dcm2niix: %s", folder, strerror(rc));
    while (waitpid(pid, &status, 0) < 0)
        if (errno != EINTR)
            return bw_error(BW_EIO, "%s: waiting for dcm2niix: %s", folder,
                            strerror(errno));
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
        char why[400];
        last_line(log, why, sizeof why);
        if (WIFEXITED(status))
            return bw_error(BW_EFORMAT, "%s: dcm2niix failed (exit %d): %s", folder,
                            WEXITSTATUS(status), why[0] ? why : "no message");
        return bw_error(BW_EIO, "%s: dcm2niix was killed by signal %d", folder,
                        WIFSIGNALED(status) ? WTERMSIG(status) : 0);
    }
    return 0;
}

int vol__dicom_convert(const char *folder, char *tmpdir, size_t tmpdir_n, char *nii,
                       size_t nii_n)
{
    const char *base = getenv("TMPDIR");
    char log[VOL_PATH_MAX], why[400];
    DIR *d;
    struct dirent *e;
    int count = 0, rc;

    tmpdir[0] = nii[0] = '\0';
    if (base == NULL || base[0] == '\0')
        base = "/tmp";
    if (snprintf(tmpdir, tmpdir_n, "%s/brickwall-dicom-XXXXXX", base) >= (int)tmpdir_n)
        return bw_error(BW_EARG, "%s: TMPDIR '%s' is too long", folder, base);
    if (mkdtemp(tmpdir) == NULL) {
        rc = bw_error(BW_EIO, "%s: cannot make a temporary directory under %s for "
                      "dcm2niix: %s", folder, base, strerror(errno));
        tmpdir[0] = '\0';
        return rc;
    }
    snprintf(log, sizeof log, "%s/dcm2niix.log", tmpdir);
    if ((rc = run_dcm2niix(folder, tmpdir, log)) < 0)
        return rc;
    if ((d = opendir(tmpdir)) == NULL)
        return bw_error(BW_EIO, "%s: cannot read %s: %s", folder, tmpdir, strerror(errno));
    while ((e = readdir(d)) != NULL) {
        size_t k = strlen(e->d_name);
        if (k > 4 && strcmp(e->d_name + k - 4, ".nii") == 0) {
            count++;
            snprintf(nii, nii_n, "%s/%s", tmpdir, e->d_name);
        }
    }
    closedir(d);
    if (count == 1)
        return 0;
    last_line(log, why, sizeof why);
    if (count == 0)
        return bw_error(BW_EFORMAT, "%s: dcm2niix made no volume from the folder: %s",
                        folder, why[0] ? why : "no message");
    return bw_error(BW_EFORMAT, "%s: dcm2niix made %d volumes (several series, "
                    "echoes or orientations in one folder): give the folder of one "
                    "series", folder, count);
}
