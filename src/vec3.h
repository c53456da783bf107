/* vec3.h - the 3-vector helpers the camera code shares (camera.c, path.c,
 * steer.c).  Header-only: each is a few flops. */
#ifndef BW_VEC3_H
#define BW_VEC3_H

#include <math.h>

static inline double vec3_dot(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* c = a x b; c may be a or b. */
static inline void vec3_cross(const double a[3], const double b[3], double c[3])
{
    double x = a[1] * b[2] - a[2] * b[1];
    double y = a[2] * b[0] - a[0] * b[2];
    double z = a[0] * b[1] - a[1] * b[0];
    c[0] = x;
    c[1] = y;
    c[2] = z;
}

static inline double vec3_norm(const double a[3]) { return sqrt(vec3_dot(a, a)); }

/* Normalises a in place and returns its former length.  A vector whose
 * squared length overflows or underflows is scaled by its largest component
 * first; a zero or non-finite vector is left as it is and its largest
 * component's magnitude (0, inf or NaN) returned, so callers test
 * `n > 0 && isfinite(n)`. */
static inline double vec3_normalize(double a[3])
{
    double n = vec3_norm(a), m;
    if (n > 0 && isfinite(n)) {
        for (int i = 0; i < 3; i++)
            a[i] /= n;
        return n;
    }
    m = fmax(fabs(a[0]), fmax(fabs(a[1]), fabs(a[2])));
    if (!(m > 0) || !isfinite(m))
        return m;
    for (int i = 0; i < 3; i++)
        a[i] /= m;
    n = vec3_norm(a);
    for (int i = 0; i < 3; i++)
        a[i] /= n;
    return n * m;
}

#endif
