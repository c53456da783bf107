/*
 * test_bw.c - bw_grow(), the one array growth the library uses: it keeps
 * the contents, doubles from the first capacity, leaves room for what was
 * asked, refuses sizes that overflow without touching the array, and does
 * nothing when there is room.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <cmocka.h>

#include "bw.h"

static void grows_keeping_contents(void **state)
{
    (void)state;
    int64_t *a = NULL, cap = 0;
    for (int64_t n = 0; n < 5000; n++) {
        assert_int_equal(bw_grow(&a, &cap, n + 1, sizeof *a, 16), 0);
        assert_true(cap >= n + 1);
        a[n] = 3 * n + 1;
    }
    for (int64_t n = 0; n < 5000; n++)
        assert_int_equal(a[n], 3 * n + 1);
    assert_int_equal(cap, 8192);   /* 16 doubled nine times */
    free(a);
}

static void jumps_to_what_is_asked(void **state)
{
    (void)state;
    double *d = NULL;
    int64_t cap = 0;
    assert_int_equal(bw_grow(&d, &cap, 1000, sizeof *d, 16), 0);
    assert_int_equal(cap, 1024);
    d[999] = 2.5;
    void *before = d;
    assert_int_equal(bw_grow(&d, &cap, 1024, sizeof *d, 16), 0);   /* room: no call */
    assert_ptr_equal(d, before);
    assert_int_equal(cap, 1024);
    assert_true(d[999] == 2.5);
    free(d);
}

static void refuses_overflow_untouched(void **state)
{
    (void)state;
    char *c = NULL;
    int64_t cap = 0;
    assert_int_equal(bw_grow(&c, &cap, 10, 1, 0), 0);
    assert_int_equal(cap, 16);     /* from 1: 1, 2, 4, 8, 16 */
    c[9] = 'x';
    void *before = c;
    assert_int_equal(bw_grow(&c, &cap, INT64_MAX, 1, 16), -BW_ENOMEM);
    assert_int_equal(bw_grow(&c, &cap, (int64_t)1 << 61, 64, 16), -BW_ENOMEM);
    assert_ptr_equal(c, before);
    assert_int_equal(cap, 16);
    assert_int_equal(c[9], 'x');
    free(c);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(grows_keeping_contents),
        cmocka_unit_test(jumps_to_what_is_asked),
        cmocka_unit_test(refuses_overflow_untouched),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
