/* scene.c - wall + camera + TF + frames, shared by render and ref. */
#include "scene.h"
#include "bw.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

int scene_load(struct scene *sc, const char *wall, const char *camera,
               const char *tf, int frames)
{
    int rc;
    memset(sc, 0, sizeof *sc);
    if (frames < 1)
        return bw_error(BW_EARG, "--frames: %d must be >= 1", frames);
    sc->frames = frames;
    if ((rc = wall_parse(wall, &sc->wall)) < 0)
        return rc;
    if ((rc = camera_parse(camera, &sc->cam)) < 0)
        return rc;
    return tf_parse(tf, &sc->tf);
}

void scene_fit_tf(struct scene *sc, double lo, double hi, int rescale,
                  enum bw_type input_type, const double *window)
{
    tf_fit(&sc->tf, lo, hi, rescale, input_type == BW_I16, window);
}

int scene_view(const struct scene *sc, const double box_lo[3], const double box_hi[3],
               int frame, struct view *v)
{
    return camera_view(&sc->cam, box_lo, box_hi, frame, sc->frames, sc->wall.view_angle,
                       wall_canvas_w(&sc->wall), wall_canvas_h(&sc->wall), v);
}

void scene_tile_path(char *buf, size_t n, const char *dir, int col, int row, int frame,
                     const char *ext)
{
    snprintf(buf, n, "%s/tile_c%d_r%d_%05d.%s", dir, col, row, frame, ext);
}

int scene_mkdir_p(const char *dir)
{
    char path[4096];
    size_t n = strlen(dir);
    if (n == 0 || n >= sizeof path)
        return bw_error(BW_EARG, "output directory '%s': bad length", dir);
    memcpy(path, dir, n + 1);
    for (size_t i = 1; i <= n; i++) {
        if (path[i] != '/' && path[i] != '\0')
            continue;
        char c = path[i];
        path[i] = '\0';
        if (mkdir(path, 0755) < 0 && errno != EEXIST)
            return bw_error(BW_EIO, "%s: cannot create directory: %s", path, strerror(errno));
        path[i] = c;
    }
    struct stat st;
    if (stat(dir, &st) < 0 || !S_ISDIR(st.st_mode))
        return bw_error(BW_EIO, "%s: not a directory", dir);
    return 0;
}

void scene_free(struct scene *sc)
{
    if (sc) {
        tf_free(&sc->tf);
        wall_free(&sc->wall);
    }
}
