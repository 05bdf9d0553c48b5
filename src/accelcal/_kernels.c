/* Per-block reductions for the still detector's streaming pass.
 *
 * The detector reduces every block of a few dozen samples to its mean, squared deviations,
 * minimum and maximum per axis. In numpy that is one pass over the samples per statistic (and
 * a transposed copy); here it is one pass in all, which is what makes the detector run near
 * the speed of reading the samples at all.
 *
 * The buffers are C-contiguous (the samples of block_stats may have any strides and one of
 * four types); the GIL is released while the loops run, so threads (Dask workers)
 * calibrate files side by side.
 *
 * The device files' decoders follow (Axivity .cwa blocks, GENEActiv .bin pages, ActiGraph
 * log.bin records): each does what a numpy reader of accelcal.io does, to the bit, and is
 * tested against it (tests/test_io_compiled.py).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

/* Check that a buffer holds at least `count` items of `itemsize` bytes (by division, so
 * that no product can overflow). */
static int
holds_items(Py_buffer *view, Py_ssize_t count, Py_ssize_t itemsize, const char *name)
{
    if (count < 0 || count > view->len / itemsize) {
        PyErr_Format(PyExc_ValueError, "%s holds %zd bytes, %zd items of %zd are needed",
                     name, view->len, count, itemsize);
        return 0;
    }
    return 1;
}

static int
holds(Py_buffer *view, Py_ssize_t count, const char *name)
{
    return holds_items(view, count, (Py_ssize_t)sizeof(double), name);
}

/* Whether the outputs of a batch of `rows` detector blocks hold them: o[0..3] the mean, m2,
 * lo and hi ((rows, 3) each), then `n_times` columns of one value a row, named `times` in
 * the error (cwa_stats, gt3x_stats, bin_stats). */
static int
holds_block_rows(Py_buffer *o, int n_times, Py_ssize_t rows, const char *times)
{
    for (int i = 0; i < 4; i++)
        if (!holds(&o[i], 3 * rows, "mean, m2, lo and hi"))
            return 0;
    for (int i = 4; i < 4 + n_times; i++)
        if (!holds(&o[i], rows, times))
            return 0;
    return 1;
}

/* The four statistics of one axis of one block from its sums (see block_stats). */
static inline void
put_stats(double *const out[4], Py_ssize_t o, double k, double ref, double s1, double s2,
          double mn, double mx)
{
    /* a NaN makes s1 NaN (comparisons skip it in mn, mx); an inf makes mn or mx infinite:
     * either way the axis of this block is not finite */
    if (isfinite(s1) && isfinite(mn) && isfinite(mx)) {
        double var = s2 - s1 * s1 / k;
        out[0][o] = ref + s1 / k;
        out[1][o] = var > 0.0 ? var : 0.0;
        out[2][o] = mn;
        out[3][o] = mx;
    } else {
        out[0][o] = out[1][o] = out[2][o] = out[3][o] = NAN;
    }
}

/* The block loop for samples of C type T, rs and cs bytes apart (rows, columns). Each sample
 * is converted to double as it is read, then the same operations follow in the same order
 * for every T: the statistics are those of the samples' float64 copy, to the bit. The three
 * axes of a row are read together (one row's bytes at a time in C order), each axis its own
 * sums: three independent chains of additions, where one axis after another would wait on
 * one chain (each axis's operations, and so its results, are those of one axis at a time). */
#define DEFINE_BLOCK_LOOP(NAME, T)                                                          \
    static void NAME(const char *acc, Py_ssize_t rs, Py_ssize_t cs, Py_ssize_t m,          \
                     Py_ssize_t size, double *const out[4])                                \
    {                                                                                      \
        for (Py_ssize_t start = 0, b = 0; start < m; start += size, b++) {                \
            Py_ssize_t len = size < m - start ? size : m - start;                          \
            double k = (double)len;                                                        \
            const char *v = acc + rs * start;                                              \
            double r0 = (double)*(const T *)v, r1 = (double)*(const T *)(v + cs);          \
            double r2 = (double)*(const T *)(v + 2 * cs);                                  \
            double a0 = 0.0, a1 = 0.0, a2 = 0.0, q0 = 0.0, q1 = 0.0, q2 = 0.0;             \
            double n0 = r0, n1 = r1, n2 = r2, x0 = r0, x1 = r1, x2 = r2;                   \
            for (Py_ssize_t i = 0; i < len; i++, v += rs) {                                \
                double y0 = (double)*(const T *)v, d0 = y0 - r0;                           \
                double y1 = (double)*(const T *)(v + cs), d1 = y1 - r1;                    \
                double y2 = (double)*(const T *)(v + 2 * cs), d2 = y2 - r2;                \
                a0 += d0;                                                                  \
                a1 += d1;                                                                  \
                a2 += d2;                                                                  \
                q0 += d0 * d0;                                                             \
                q1 += d1 * d1;                                                             \
                q2 += d2 * d2;                                                             \
                n0 = y0 < n0 ? y0 : n0;                                                    \
                n1 = y1 < n1 ? y1 : n1;                                                    \
                n2 = y2 < n2 ? y2 : n2;                                                    \
                x0 = y0 > x0 ? y0 : x0;                                                    \
                x1 = y1 > x1 ? y1 : x1;                                                    \
                x2 = y2 > x2 ? y2 : x2;                                                    \
            }                                                                              \
            put_stats(out, 3 * b, k, r0, a0, q0, n0, x0);                                  \
            put_stats(out, 3 * b + 1, k, r1, a1, q1, n1, x1);                              \
            put_stats(out, 3 * b + 2, k, r2, a2, q2, n2, x2);                              \
        }                                                                                  \
    }

DEFINE_BLOCK_LOOP(block_loop_f64, double)
DEFINE_BLOCK_LOOP(block_loop_f32, float)
DEFINE_BLOCK_LOOP(block_loop_i16, int16_t)
DEFINE_BLOCK_LOOP(block_loop_i32, int32_t)

typedef void (*block_loop)(const char *, Py_ssize_t, Py_ssize_t, Py_ssize_t, Py_ssize_t,
                           double *const[4]);

/* The loop for a buffer's samples: native float64 ('d'), float32 ('f'), int16 ('h') or
 * int32 ('i', or 'l' where a long has 4 bytes), by format code and item size; NULL for any
 * other (another byte order, another type). */
static block_loop
loop_for(const Py_buffer *view)
{
    const char *f = view->format;
    if (f == NULL)
        return NULL;
    if (f[0] == '@' || f[0] == '=')  /* native byte order */
        f++;
    if (f[0] == '\0' || f[1] != '\0')
        return NULL;
    Py_ssize_t size = view->itemsize;
    switch (f[0]) {
    case 'd':
        return size == (Py_ssize_t)sizeof(double) ? block_loop_f64 : NULL;
    case 'f':
        return size == (Py_ssize_t)sizeof(float) ? block_loop_f32 : NULL;
    case 'h':
        return size == (Py_ssize_t)sizeof(int16_t) ? block_loop_i16 : NULL;
    case 'i':
    case 'l':
        return size == (Py_ssize_t)sizeof(int32_t) ? block_loop_i32 : NULL;
    default:
        return NULL;
    }
}

/* block_stats(acc, m, size, mean, m2, lo, hi)
 *
 * acc: m rows of 3 samples, float64, float32, int16 or int32 (native byte order, aligned),
 * any strides (a C- or Fortran-ordered array or a slice of one, a reader's counts: no copy
 * to make it contiguous or float64). Block b covers rows [b*size, min((b+1)*size, m)); the
 * outputs (float64) are nb = ceil(m / size) rows of 3. Every sample is converted to double
 * and summed in double: the results are those of acc.astype(float64), to the bit. Sums run
 * about the block's first sample, so the squared deviations do not cancel for raw counts
 * with large offsets. An axis with any non-finite sample in a block gets NaN for all four
 * statistics.
 */
static PyObject *
block_stats(PyObject *self, PyObject *args)
{
    PyObject *acc_o;
    Py_buffer acc_v = {0}, mean_v, m2_v, lo_v, hi_v;
    Py_ssize_t m, size;
    if (!PyArg_ParseTuple(args, "Onnw*w*w*w*", &acc_o, &m, &size, &mean_v, &m2_v, &lo_v,
                          &hi_v))
        return NULL;
    PyObject *result = NULL;
    int have_acc = 0;
    if (m < 0 || size < 1 || m > PY_SSIZE_T_MAX / 3 - size) {
        PyErr_SetString(PyExc_ValueError, "need 0 <= m (not huge) and size >= 1");
        goto done;
    }
    if (PyObject_GetBuffer(acc_o, &acc_v, PyBUF_RECORDS_RO) < 0)
        goto done;
    have_acc = 1;
    block_loop loop = loop_for(&acc_v);
    Py_ssize_t item = acc_v.itemsize;
    if (loop == NULL || acc_v.ndim != 2 || acc_v.shape[1] != 3 || acc_v.shape[0] < m ||
        acc_v.strides[0] % item || acc_v.strides[1] % item ||
        (uintptr_t)acc_v.buf % (uintptr_t)item) {
        PyErr_Format(PyExc_ValueError, "acc must be an aligned (>= %zd, 3) float64, float32, "
                     "int16 or int32 array in native byte order", m);
        goto done;
    }
    Py_ssize_t nb = (m + size - 1) / size;
    if (!holds(&mean_v, 3 * nb, "mean") || !holds(&m2_v, 3 * nb, "m2") ||
        !holds(&lo_v, 3 * nb, "lo") || !holds(&hi_v, 3 * nb, "hi"))
        goto done;
    double *const out[4] = {(double *)mean_v.buf, (double *)m2_v.buf, (double *)lo_v.buf,
                            (double *)hi_v.buf};

    Py_BEGIN_ALLOW_THREADS
    loop((const char *)acc_v.buf, acc_v.strides[0], acc_v.strides[1], m, size, out);
    Py_END_ALLOW_THREADS

    result = Py_NewRef(Py_None);
done:
    if (have_acc)
        PyBuffer_Release(&acc_v);
    PyBuffer_Release(&mean_v);
    PyBuffer_Release(&m2_v);
    PyBuffer_Release(&lo_v);
    PyBuffer_Release(&hi_v);
    return result;
}

/* block_keep(mean, m2, lo, hi, nb, bound, rail_level, rail_count, rail_m2,
 *            t_mean, t_m2, t_lo, t_hi, t_flat, rows) -> (kept, first_bad)
 *
 * The rest of a chunk's work on its nb blocks (statistics from block_stats), in one pass:
 * - a block is flat when every axis' minimum equals its maximum (imputed or idle-sleep data);
 * - a block is kept unless some axis' squared deviations exceed `bound` (motion no window
 *   below the cap can hold; NaN compares false, so a block with non-finite samples stays)
 *   or when it is flat;
 * - the kept blocks' mean (float64), m2, lo, hi (float32) and flat flag are written to the
 *   t_* rows 0.., and their block numbers to `rows`;
 * - the rails fold in every block's extremes as float32: rail_level (6 float64: the highest
 *   x, y, z, then the lowest), rail_count (6 int64: blocks at that level) and rail_m2
 *   (6 float64: the largest squared deviations on that axis among those blocks), updated in
 *   place.
 * Returns the number kept and the first block with a non-finite mean (-1 if none).
 */
static PyObject *
block_keep(PyObject *self, PyObject *args)
{
    Py_buffer v[13];
    Py_ssize_t nb;
    double bound;
    if (!PyArg_ParseTuple(args, "y*y*y*y*ndw*w*w*w*w*w*w*w*w*", &v[0], &v[1], &v[2], &v[3],
                          &nb, &bound, &v[4], &v[5], &v[6], &v[7], &v[8], &v[9], &v[10],
                          &v[11], &v[12]))
        return NULL;
    int nv = 13;
    PyObject *result = NULL;
    if (nb < 0 || nb > PY_SSIZE_T_MAX / 3) {
        PyErr_SetString(PyExc_ValueError, "need 0 <= nb (not huge)");
        goto done;
    }
    if (!holds(&v[0], 3 * nb, "mean") || !holds(&v[1], 3 * nb, "m2") ||
        !holds(&v[2], 3 * nb, "lo") || !holds(&v[3], 3 * nb, "hi") ||
        !holds(&v[4], 6, "rail_level") ||
        !holds_items(&v[5], 6, (Py_ssize_t)sizeof(int64_t), "rail_count") ||
        !holds(&v[6], 6, "rail_m2") || !holds(&v[7], 3 * nb, "t_mean") ||
        !holds_items(&v[8], 3 * nb, (Py_ssize_t)sizeof(float), "t_m2") ||
        !holds_items(&v[9], 3 * nb, (Py_ssize_t)sizeof(float), "t_lo") ||
        !holds_items(&v[10], 3 * nb, (Py_ssize_t)sizeof(float), "t_hi") ||
        !holds_items(&v[11], nb, 1, "t_flat") ||
        !holds_items(&v[12], nb, (Py_ssize_t)sizeof(int64_t), "rows"))
        goto done;
    const double *mean = (const double *)v[0].buf, *m2 = (const double *)v[1].buf;
    const double *lo = (const double *)v[2].buf, *hi = (const double *)v[3].buf;
    double *level = (double *)v[4].buf;
    int64_t *count = (int64_t *)v[5].buf;
    double *rail_m2 = (double *)v[6].buf;
    double *t_mean = (double *)v[7].buf;
    float *t_m2 = (float *)v[8].buf, *t_lo = (float *)v[9].buf, *t_hi = (float *)v[10].buf;
    unsigned char *t_flat = (unsigned char *)v[11].buf;
    int64_t *rows = (int64_t *)v[12].buf;
    Py_ssize_t kept = 0, first_bad = -1;

    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t b = 0; b < nb; b++) {
        const Py_ssize_t o = 3 * b;
        int flat = 1, over = 0;
        for (int j = 0; j < 3; j++) {
            flat &= hi[o + j] == lo[o + j];
            over |= m2[o + j] > bound;
            if (first_bad < 0 && !isfinite(mean[o + j]))
                first_bad = b;
            double q = m2[o + j];
            double h = (double)(float)hi[o + j], l = (double)(float)lo[o + j];
            if (isfinite(h)) {
                if (h > level[j]) {
                    level[j] = h;
                    count[j] = 0;
                    rail_m2[j] = 0.0;
                }
                if (h == level[j]) {
                    count[j]++;
                    rail_m2[j] = q > rail_m2[j] ? q : rail_m2[j];
                }
            }
            if (isfinite(l)) {
                if (l < level[3 + j]) {
                    level[3 + j] = l;
                    count[3 + j] = 0;
                    rail_m2[3 + j] = 0.0;
                }
                if (l == level[3 + j]) {
                    count[3 + j]++;
                    rail_m2[3 + j] = q > rail_m2[3 + j] ? q : rail_m2[3 + j];
                }
            }
        }
        if (over && !flat)
            continue;
        const Py_ssize_t r = 3 * kept;
        for (int j = 0; j < 3; j++) {
            t_mean[r + j] = mean[o + j];
            t_m2[r + j] = (float)m2[o + j];
            t_lo[r + j] = (float)lo[o + j];
            t_hi[r + j] = (float)hi[o + j];
        }
        t_flat[kept] = (unsigned char)flat;
        rows[kept++] = b;
    }
    Py_END_ALLOW_THREADS

    result = Py_BuildValue("nn", kept, first_bad);
done:
    for (int i = 0; i < nv; i++)
        PyBuffer_Release(&v[i]);
    return result;
}

/* run_sums(n, mean, m2, temp, lo, hi, k, cn, c1, c2, ct, ctn) -> has_temperature
 *
 * Cumulative sums over the blocks of k disjoint ranges [lo, hi) laid end to end (rows), each
 * range about its own reference, its first block's mean: cn (rows + 1) of the counts, c1 and
 * c2 (rows + 1 x 3) of the counts times the mean's departure and of the squared deviations
 * about the reference, ct and ctn (rows + 1) of the finite temperatures times the counts and
 * of those counts. Row 0 is zero. The sums run in the order of np.cumsum, with the same
 * operations, so the results are numpy's to the bit. n int32, mean float64 x 3, m2 float32
 * x 3, temp float32.
 */
static PyObject *
run_sums(PyObject *self, PyObject *args)
{
    Py_buffer v[11];
    Py_ssize_t k;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*nw*w*w*w*w*", &v[0], &v[1], &v[2], &v[3], &v[4],
                          &v[5], &k, &v[6], &v[7], &v[8], &v[9], &v[10]))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t nb = v[0].len / (Py_ssize_t)sizeof(int32_t), rows = 0;
    if (k < 0 || !holds(&v[1], 3 * nb, "mean") ||
        !holds_items(&v[2], 3 * nb, (Py_ssize_t)sizeof(float), "m2") ||
        !holds_items(&v[3], nb, (Py_ssize_t)sizeof(float), "temp") ||
        !holds_items(&v[4], k, (Py_ssize_t)sizeof(int64_t), "lo") ||
        !holds_items(&v[5], k, (Py_ssize_t)sizeof(int64_t), "hi")) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "need k >= 0");
        goto done;
    }
    const int32_t *n = (const int32_t *)v[0].buf;
    const double *mean = (const double *)v[1].buf;
    const float *m2 = (const float *)v[2].buf, *temp = (const float *)v[3].buf;
    const int64_t *lo = (const int64_t *)v[4].buf, *hi = (const int64_t *)v[5].buf;
    for (Py_ssize_t r = 0; r < k; r++) {
        if (lo[r] < 0 || hi[r] <= lo[r] || hi[r] > nb) {
            PyErr_Format(PyExc_ValueError, "range %zd is [%lld, %lld), outside [0, %zd) or "
                         "empty", r, (long long)lo[r], (long long)hi[r], nb);
            goto done;
        }
        rows += (Py_ssize_t)(hi[r] - lo[r]);
        if (rows > PY_SSIZE_T_MAX / 3 - 1) {  /* overlapping ranges could count past this */
            PyErr_SetString(PyExc_ValueError, "the ranges hold too many rows");
            goto done;
        }
    }
    if (!holds(&v[6], rows + 1, "cn") || !holds(&v[7], 3 * (rows + 1), "c1") ||
        !holds(&v[8], 3 * (rows + 1), "c2") || !holds(&v[9], rows + 1, "ct") ||
        !holds(&v[10], rows + 1, "ctn"))
        goto done;
    double *cn = (double *)v[6].buf, *c1 = (double *)v[7].buf, *c2 = (double *)v[8].buf;
    double *ct = (double *)v[9].buf, *ctn = (double *)v[10].buf;
    int any_temp = 0;

    Py_BEGIN_ALLOW_THREADS
    double sn = 0.0, st = 0.0, stn = 0.0, s1[3] = {0.0, 0.0, 0.0}, s2[3] = {0.0, 0.0, 0.0};
    cn[0] = ct[0] = ctn[0] = 0.0;
    for (int j = 0; j < 3; j++)
        c1[j] = c2[j] = 0.0;
    Py_ssize_t row = 0;
    for (Py_ssize_t r = 0; r < k; r++) {
        const double *ref = mean + 3 * lo[r];
        for (Py_ssize_t b = (Py_ssize_t)lo[r]; b < (Py_ssize_t)hi[r]; b++) {
            double w = (double)n[b], t = (double)temp[b];
            row++;
            sn += w;
            cn[row] = sn;
            for (int j = 0; j < 3; j++) {
                double c = mean[3 * b + j] - ref[j];
                double cw = c * w, cc = c * c, ccw = cc * w;
                s1[j] += cw;
                s2[j] += (double)m2[3 * b + j] + ccw;
                c1[3 * row + j] = s1[j];
                c2[3 * row + j] = s2[j];
            }
            if (isfinite(t)) {
                any_temp = 1;
                st += t * w;
                stn += w;
            } else {
                st += 0.0 * w;
                stn += 0.0;
            }
            ct[row] = st;
            ctn[row] = stn;
        }
    }
    Py_END_ALLOW_THREADS

    result = PyBool_FromLong(any_temp);
done:
    for (int i = 0; i < 11; i++)
        PyBuffer_Release(&v[i]);
    return result;
}

/* The k-th smallest of x[0..n) (0-based), reordering x: the order statistic by Hoare's
 * selection, expected O(n). */
static double
select_kth(double *x, Py_ssize_t n, Py_ssize_t k)
{
    Py_ssize_t lo = 0, hi = n - 1;
    while (lo < hi) {
        double pivot = x[lo + (hi - lo) / 2];
        Py_ssize_t i = lo, j = hi;
        while (i <= j) {
            while (x[i] < pivot)
                i++;
            while (x[j] > pivot)
                j--;
            if (i <= j) {
                double t = x[i];
                x[i++] = x[j];
                x[j--] = t;
            }
        }
        if (k <= j)
            hi = j;
        else if (k >= i)
            lo = i;
        else
            break;
    }
    return x[k];
}

/* range_median(m2, n, lo, hi, k, out)
 *
 * For each of k block ranges [lo, hi) and each axis, the median of the blocks' within-block
 * variances m2 / max(n - 1, 1) (m2 float32, nb x 3; n int32), into out (float64, k x 3), as
 * np.median computes it: the middle value, or the mean of the two middle values; NaN where
 * a range holds a NaN.
 */
static PyObject *
range_median(PyObject *self, PyObject *args)
{
    Py_buffer m2_v, n_v, lo_v, hi_v, out_v;
    Py_ssize_t k;
    if (!PyArg_ParseTuple(args, "y*y*y*y*nw*", &m2_v, &n_v, &lo_v, &hi_v, &k, &out_v))
        return NULL;
    PyObject *result = NULL;
    double *work = NULL;
    Py_ssize_t nb = n_v.len / (Py_ssize_t)sizeof(int32_t);
    if (k < 0 || k > PY_SSIZE_T_MAX / 3) {
        PyErr_SetString(PyExc_ValueError, "need 0 <= k (not huge)");
        goto done;
    }
    if (!holds_items(&m2_v, 3 * nb, (Py_ssize_t)sizeof(float), "m2") ||
        !holds_items(&lo_v, k, (Py_ssize_t)sizeof(int64_t), "lo") ||
        !holds_items(&hi_v, k, (Py_ssize_t)sizeof(int64_t), "hi") ||
        !holds(&out_v, 3 * k, "out"))
        goto done;
    const float *m2 = (const float *)m2_v.buf;
    const int32_t *n = (const int32_t *)n_v.buf;
    const int64_t *lo = (const int64_t *)lo_v.buf, *hi = (const int64_t *)hi_v.buf;
    double *out = (double *)out_v.buf;
    Py_ssize_t longest = 0;
    for (Py_ssize_t r = 0; r < k; r++) {
        if (lo[r] < 0 || hi[r] <= lo[r] || hi[r] > nb) {
            PyErr_Format(PyExc_ValueError, "range %zd is [%lld, %lld), outside [0, %zd) or "
                         "empty", r, (long long)lo[r], (long long)hi[r], nb);
            goto done;
        }
        if (hi[r] - lo[r] > longest)
            longest = (Py_ssize_t)(hi[r] - lo[r]);
    }
    work = PyMem_RawMalloc((size_t)(longest > 0 ? longest : 1) * sizeof(double));
    if (work == NULL) {
        PyErr_NoMemory();
        goto done;
    }

    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < k; r++) {
        Py_ssize_t len = (Py_ssize_t)(hi[r] - lo[r]);
        for (int j = 0; j < 3; j++) {
            int nan = 0;
            for (Py_ssize_t i = 0; i < len; i++) {
                Py_ssize_t b = (Py_ssize_t)lo[r] + i;
                double dof = n[b] - 1 > 1 ? (double)(n[b] - 1) : 1.0;
                work[i] = (double)m2[3 * b + j] / dof;
                nan |= isnan(work[i]);
            }
            double med;
            if (nan) {
                med = NAN;
            } else {
                med = select_kth(work, len, len / 2);
                if (len % 2 == 0) {  /* the largest below the upper middle */
                    double below = work[0];
                    for (Py_ssize_t i = 1; i < len / 2; i++)
                        below = work[i] > below ? work[i] : below;
                    med = (below + med) / 2.0;
                }
            }
            out[3 * r + j] = med;
        }
    }
    Py_END_ALLOW_THREADS

    result = Py_NewRef(Py_None);
done:
    PyMem_RawFree(work);
    PyBuffer_Release(&m2_v);
    PyBuffer_Release(&n_v);
    PyBuffer_Release(&lo_v);
    PyBuffer_Release(&hi_v);
    PyBuffer_Release(&out_v);
    return result;
}

/* block_mean(x, m, size, out): mean of the finite values of each block of x (NaN where a
 * block has none); blocks as in block_stats. */
static PyObject *
block_mean(PyObject *self, PyObject *args)
{
    Py_buffer x_v, out_v;
    Py_ssize_t m, size;
    if (!PyArg_ParseTuple(args, "y*nnw*", &x_v, &m, &size, &out_v))
        return NULL;
    PyObject *result = NULL;
    if (m < 0 || size < 1 || m > PY_SSIZE_T_MAX - size) {
        PyErr_SetString(PyExc_ValueError, "need 0 <= m (not huge) and size >= 1");
        goto done;
    }
    Py_ssize_t nb = (m + size - 1) / size;
    if (!holds(&x_v, m, "x") || !holds(&out_v, nb, "out"))
        goto done;
    const double *x = (const double *)x_v.buf;
    double *out = (double *)out_v.buf;

    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t b = 0; b < nb; b++) {
        Py_ssize_t start = b * size;
        Py_ssize_t stop = start + size < m ? start + size : m;
        double total = 0.0;
        Py_ssize_t count = 0;
        for (Py_ssize_t i = start; i < stop; i++) {
            if (isfinite(x[i])) {
                total += x[i];
                count++;
            }
        }
        out[b] = count ? total / (double)count : NAN;
    }
    Py_END_ALLOW_THREADS

    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&x_v);
    PyBuffer_Release(&out_v);
    return result;
}

/* window_std(n, mean, m2, nb, w, out)
 *
 * Per-axis standard deviation of the samples of every w consecutive blocks, pooled exactly
 * from the blocks' counts (int32, nb), means (float64, nb x 3) and squared deviations
 * (float32, nb x 3): the within-block squares plus the blocks' spread about the window's
 * mean. out is float32, (nb - w + 1) x 3.
 */
static PyObject *
window_std(PyObject *self, PyObject *args)
{
    Py_buffer n_v, mean_v, m2_v, out_v;
    Py_ssize_t nb, w;
    if (!PyArg_ParseTuple(args, "y*y*y*nnw*", &n_v, &mean_v, &m2_v, &nb, &w, &out_v))
        return NULL;
    PyObject *result = NULL;
    if (nb < 0 || w < 1 || w > nb || nb > PY_SSIZE_T_MAX / 3) {
        PyErr_SetString(PyExc_ValueError, "need 1 <= w <= nb (not huge)");
        goto done;
    }
    Py_ssize_t nwin = nb - w + 1;
    if (!holds_items(&n_v, nb, (Py_ssize_t)sizeof(int32_t), "n") ||
        !holds_items(&m2_v, 3 * nb, (Py_ssize_t)sizeof(float), "m2") ||
        !holds_items(&out_v, 3 * nwin, (Py_ssize_t)sizeof(float), "out") ||
        !holds(&mean_v, 3 * nb, "mean"))
        goto done;
    const int32_t *n = (const int32_t *)n_v.buf;
    const double *mean = (const double *)mean_v.buf;
    const float *m2 = (const float *)m2_v.buf;
    float *out = (float *)out_v.buf;

    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t a = 0; a < nwin; a++) {
        double total = 0.0;
        for (Py_ssize_t b = a; b < a + w; b++)
            total += (double)n[b];
        for (int j = 0; j < 3; j++) {
            double s1 = 0.0, ss = 0.0;
            for (Py_ssize_t b = a; b < a + w; b++)
                s1 += (double)n[b] * mean[3 * b + j];
            double mu = s1 / total;
            for (Py_ssize_t b = a; b < a + w; b++) {
                double d = mean[3 * b + j] - mu;
                ss += (double)m2[3 * b + j] + (double)n[b] * d * d;
            }
            double dof = total - 1.0 > 1.0 ? total - 1.0 : 1.0;
            out[3 * a + j] = (float)sqrt((ss > 0.0 ? ss : 0.0) / dof);
        }
    }
    Py_END_ALLOW_THREADS

    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&n_v);
    PyBuffer_Release(&mean_v);
    PyBuffer_Release(&m2_v);
    PyBuffer_Release(&out_v);
    return result;
}

/* ---------------------------------------------------------------------------------------
 * Axivity .cwa data blocks (Open Movement cwa.h, OM_READER_DATA_PACKET): 512 bytes each,
 * little-endian, "AX" at 0, the RTC timestamp at 14, lightScale at 18, temperature at 20,
 * the rate code at 24, numAxesBPS at 25, the samples from 30, a checksum word at 510.
 * cwa_check finds the valid blocks, cwa_decode turns the samples of valid blocks into the
 * arrays `accelcal.io.cwa` yields, with the same operations in the same order as its numpy
 * decoder (the reference), so that every value is that decoder's to the bit.
 */
#define CWA_BLOCK 512

static inline unsigned
le16(const unsigned char *b)
{
    return (unsigned)b[0] | ((unsigned)b[1] << 8);
}

static inline uint32_t
le32(const unsigned char *b)
{
    return (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) |
           ((uint32_t)b[3] << 24);
}

/* The packed RTC time YYYYYYMM MMDDDDDh hhhhmmmm mmssssss (year from 2000) as seconds since
 * 1970 (days from civil, H. Hinnant); 0 when it is not a date. */
static int
cwa_epoch(uint32_t v, int64_t *sec)
{
    static const int dim[13] = {31, 31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
    int64_t year = ((v >> 26) & 0x3F) + 2000, month = (v >> 22) & 0x0F, day = (v >> 17) & 0x1F;
    int64_t hour = (v >> 12) & 0x1F, minute = (v >> 6) & 0x3F, second = v & 0x3F;
    int leap = year % 4 == 0 && (year % 100 != 0 || year % 400 == 0);
    if (month < 1 || month > 12 || day < 1 || day > dim[month] + (month == 2 && leap) ||
        hour >= 24 || minute >= 60 || second >= 60)
        return 0;
    int64_t y = year - (month <= 2), era = y / 400, yoe = y - era * 400;
    int64_t mp = month > 2 ? month - 3 : month + 9;
    int64_t doe = yoe * 365 + yoe / 4 - yoe / 100 + (153 * mp + 2) / 5 + day - 1;
    *sec = (era * 146097 + doe - 719468) * 86400 + hour * 3600 + minute * 60 + second;
    return 1;
}

/* cwa_check(raw, k, ok, sec) -> valid
 *
 * For each of the k 512-byte blocks of raw: ok (uint8) 1 when it has the "AX" magic, a
 * 16-bit word sum of 0 (or rate code 0: very old files) and a timestamp that is a date,
 * and sec (int64) its timestamp in seconds since 1970 (0 where not a date). Returns the
 * number of valid blocks.
 */
static PyObject *
cwa_check(PyObject *self, PyObject *args)
{
    Py_buffer raw_v, ok_v, sec_v;
    Py_ssize_t k;
    if (!PyArg_ParseTuple(args, "y*nw*w*", &raw_v, &k, &ok_v, &sec_v))
        return NULL;
    PyObject *result = NULL;
    if (k < 0 || !holds_items(&raw_v, k, CWA_BLOCK, "raw") || !holds_items(&ok_v, k, 1, "ok") ||
        !holds_items(&sec_v, k, (Py_ssize_t)sizeof(int64_t), "sec")) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "need k >= 0");
        goto done;
    }
    const unsigned char *raw = (const unsigned char *)raw_v.buf;
    unsigned char *ok = (unsigned char *)ok_v.buf;
    int64_t *sec = (int64_t *)sec_v.buf;
    Py_ssize_t valid = 0;

    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t b = 0; b < k; b++) {
        const unsigned char *blk = raw + (size_t)b * CWA_BLOCK;
        unsigned sum = 0;
        for (int i = 0; i < CWA_BLOCK; i += 2)
            sum += le16(blk + i);
        sec[b] = 0;
        int date = cwa_epoch(le32(blk + 14), &sec[b]);
        ok[b] = (unsigned char)(le16(blk) == 0x5841 && ((sum & 0xFFFF) == 0 || blk[24] == 0) &&
                                date);
        valid += ok[b];
    }
    Py_END_ALLOW_THREADS

    result = PyLong_FromSsize_t(valid);
done:
    PyBuffer_Release(&raw_v);
    PyBuffer_Release(&ok_v);
    PyBuffer_Release(&sec_v);
    return result;
}

/* cwa_times(raw, idx, sec, nps, fractional, max_samples, last, first_ns, count, anchor,
 *           temp) -> (forward, last)
 *
 * For the k valid blocks raw[idx[b]] (idx int64; sec: the RTC seconds of every block of
 * raw, from cwa_check): first_ns (int64) the time of sample 0, from the RTC seconds, the
 * 15-bit fraction of a second when `fractional` (the file's format) and timestampOffset,
 * as `accelcal.io.cwa._first_ns_of` computes it; count (int64) the samples it holds (at
 * most max_samples); anchor (float64) first_ns in seconds; temp (float64) the temperature
 * in degC, (raw & 0x3FF) * 75 / 256 - 50. Returns whether every block holds samples and
 * starts after the last sample before it (`last` s, before the first), and the time of
 * the last sample (float64 s, as `accelcal.io._readers._seconds` gives it).
 */
static PyObject *
cwa_times(PyObject *self, PyObject *args)
{
    Py_buffer v[7];
    long long nps, max_samples;
    int fractional;
    double last;
    if (!PyArg_ParseTuple(args, "y*y*y*LiLdw*w*w*w*", &v[0], &v[1], &v[2], &nps, &fractional,
                          &max_samples, &last, &v[3], &v[4], &v[5], &v[6]))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t k = v[1].len / (Py_ssize_t)sizeof(int64_t);
    Py_ssize_t blocks = v[0].len / CWA_BLOCK;
    if (!holds_items(&v[2], blocks, (Py_ssize_t)sizeof(int64_t), "sec") ||
        !holds_items(&v[3], k, (Py_ssize_t)sizeof(int64_t), "first_ns") ||
        !holds_items(&v[4], k, (Py_ssize_t)sizeof(int64_t), "count") ||
        !holds(&v[5], k, "anchor") || !holds(&v[6], k, "temp"))
        goto done;
    if (nps < 1 || max_samples < 0) {
        PyErr_SetString(PyExc_ValueError, "need nps >= 1 and max_samples >= 0");
        goto done;
    }
    const unsigned char *raw = (const unsigned char *)v[0].buf;
    const int64_t *idx = (const int64_t *)v[1].buf, *sec = (const int64_t *)v[2].buf;
    for (Py_ssize_t b = 0; b < k; b++) {
        if (idx[b] < 0 || idx[b] >= blocks) {
            PyErr_Format(PyExc_ValueError, "block %zd: index %lld of %zd", b,
                         (long long)idx[b], blocks);
            goto done;
        }
    }
    int64_t *first = (int64_t *)v[3].buf, *count = (int64_t *)v[4].buf;
    double *anchor = (double *)v[5].buf, *temp = (double *)v[6].buf;
    const int64_t freq = 1000000000 / nps;
    int forward = 1;

    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t b = 0; b < k; b++) {
        const unsigned char *blk = raw + (size_t)idx[b] * CWA_BLOCK;
        int64_t shift = (int16_t)le16(blk + 26), origin = sec[idx[b]] * 1000000000;
        if (fractional) {
            int64_t frac = (int64_t)(le16(blk + 4) & 0x7FFF) << 1;
            shift += (frac * freq) >> 16;
            origin += (frac * 1000000000) >> 16;
        }
        first[b] = origin - shift * nps;
        int64_t n = le16(blk + 28);
        count[b] = n < max_samples ? n : max_samples;
        anchor[b] = (double)first[b] / 1e9;
        temp[b] = (double)(le16(blk + 20) & 0x3FF) * 75.0 / 256.0 - 50.0;
        forward &= count[b] > 0 && anchor[b] > last;
        last = (double)(first[b] + (count[b] - 1) * nps) / 1e9;
    }
    Py_END_ALLOW_THREADS

    result = Py_BuildValue("Nd", PyBool_FromLong(forward), last);
done:
    for (int i = 0; i < 7; i++)
        PyBuffer_Release(&v[i]);
    return result;
}

/* The item size of a writable float buffer: 4 ('f') or 8 ('d'), 0 for anything else. */
static Py_ssize_t
float_size(const Py_buffer *view)
{
    const char *f = view->format;
    if (f == NULL)
        return 0;
    if (f[0] == '@' || f[0] == '=')
        f++;
    if (f[0] == 'f' && f[1] == '\0' && view->itemsize == 4)
        return 4;
    if (f[0] == 'd' && f[1] == '\0' && view->itemsize == 8)
        return 8;
    return 0;
}

/* The layout of one decode: format parameters and the output arrays. */
typedef struct {
    int packed, axes;          /* packed 10-bit triplets, or 16-bit samples of `axes` axes */
    int64_t nps;               /* nanoseconds per sample */
    double scale, unit, gyro;  /* g per count, output units per g, gyroscope per count */
    Py_ssize_t n_out;          /* samples the outputs hold */
    float *acc32;              /* (n_out, 3), or NULL: then acc64 */
    double *acc64, *time, *temp, *gyro_out;  /* gyro_out may be NULL */
} cwa_out;

static inline double
sext10(uint32_t v)
{
    int32_t x = (int32_t)(v & 0x3FF);
    return (double)(x >= 0x200 ? x - 0x400 : x);
}

/* Little-endian int16 at b, as the platform reads it where it is little-endian. */
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
static inline int16_t
i16le(const unsigned char *b)
{
    int16_t v;
    memcpy(&v, b, sizeof v);
    return v;
}
#else
static inline int16_t
i16le(const unsigned char *b)
{
    return (int16_t)le16(b);
}
#endif

/* The samples [j0, j1) of one block, written from output row o0: times and temperatures,
 * then the samples, in loops specialised by layout. In float32 the products are those of
 * the float64 decoder: small integers times a power of two, exact in either type. */
static void
cwa_block(const cwa_out *L, const unsigned char *blk, int64_t first_ns, Py_ssize_t j0,
          Py_ssize_t j1, Py_ssize_t o0, double a0, double a1, double t0, double t1)
{
    /* np.interp between this block's (time, temperature) anchor and the next one's; the
     * last block holds its own value (a1 NaN: slope 0). At the anchor itself (j = 0) both
     * give t0; the other samples lie strictly between the two anchors. */
    const double slope = isnan(a1) ? 0.0 : (t1 - t0) / (a1 - a0);
    const int64_t nps = L->nps, ns0 = first_ns + (int64_t)j0 * nps;
    const Py_ssize_t m = j1 - j0;
    double *restrict time = L->time + o0, *restrict temp = L->temp + o0;
    for (Py_ssize_t i = 0; i < m; i++) {
        double t = (double)(ns0 + (int64_t)i * nps) / 1e9;
        time[i] = t;
        temp[i] = slope * (t - a0) + t0;
    }
    const int axes = L->axes, first_axis = axes >= 6 ? 3 : 0;  /* AX6: the gyroscope first */
    const size_t step = L->packed ? 4 : 2 * (size_t)axes;       /* bytes per sample */
    const unsigned char *s = blk + 30 + (size_t)j0 * step;
    if (L->acc32 != NULL) {
        const float scale = (float)L->scale;
        float *restrict out = L->acc32 + 3 * o0;
        if (L->packed) {
            for (Py_ssize_t i = 0; i < m; i++) {
                uint32_t w = le32(s + 4 * i), e = w >> 30;
                for (int a = 0; a < 3; a++) {
                    int32_t v = (int32_t)((w >> (10 * a)) & 0x3FF);
                    out[3 * i + a] = (float)((v >= 0x200 ? v - 0x400 : v) * (1 << e)) * scale;
                }
            }
        } else if (axes == 3) {  /* x, y, z, x, y, z, ...: one run of 3 m values */
            for (Py_ssize_t i = 0; i < 3 * m; i++)
                out[i] = (float)i16le(s + 2 * i) * scale;
        } else {
            for (Py_ssize_t i = 0; i < m; i++)
                for (int a = 0; a < 3; a++)
                    out[3 * i + a] = (float)i16le(s + step * i + 2 * (first_axis + a)) * scale;
        }
    } else {
        const double scale = L->scale, unit = L->unit;
        double *restrict out = L->acc64 + 3 * o0;
        for (Py_ssize_t i = 0; i < m; i++)
            for (int a = 0; a < 3; a++) {
                double g;
                if (L->packed) {
                    uint32_t w = le32(s + 4 * i);
                    g = sext10(w >> (10 * a)) * ((double)(1 << (w >> 30)) * scale);
                } else {
                    g = (double)i16le(s + step * i + 2 * (first_axis + a)) * scale;
                }
                out[3 * i + a] = unit == 1.0 ? g : g * unit;
            }
    }
    if (L->gyro_out != NULL) {
        const double gs = L->gyro;
        double *restrict out = L->gyro_out + 3 * o0;
        for (Py_ssize_t i = 0; i < m; i++)
            for (int a = 0; a < 3; a++)
                out[3 * i + a] = (double)i16le(s + step * i + 2 * a) * gs;
    }
}

/* cwa_decode(raw, idx, first_ns, count, pos, anchor, temp, packed, axes, nps, scale, unit,
 *            gyro_scale, acc, time, temperature, gyro)
 *
 * The samples of the k blocks raw[idx[b]] (idx, first_ns, count, pos: k int64 each; anchor,
 * temp: k + 1 float64, the last the next block's or NaN) into the outputs of n samples
 * (time, temperature: n float64; acc: (n, 3) float32 or float64; gyro: (n, 3) float64 or
 * None): sample j of block b goes to row pos[b] + j when that row lies in [0, n), so that a
 * block cut by the end of one chunk continues in the next. Sample j of a block is at
 * first_ns + j * nps ns, written as float64 seconds; its temperature is interpolated
 * between the block's anchor (time, degC) and the next one's as np.interp does. A packed
 * sample is three 10-bit fields times 2^e * scale g; a 16-bit one, of `axes` axes (the
 * accelerometer in 3..5 of 6 or 9, after the gyroscope), its counts times scale. acc is in
 * g times `unit` (float32 only when unit is 1: exact, the counts are small integers times a
 * power of two).
 */
static PyObject *
cwa_decode(PyObject *self, PyObject *args)
{
    Py_buffer v[7], acc_v = {0}, time_v, temp_v, gyro_v = {0};
    int packed, axes, have_acc = 0, have_gyro = 0;
    long long nps;
    double scale, unit, gyro_scale;
    PyObject *acc_o, *gyro_o;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*iiLdddOw*w*O", &v[0], &v[1], &v[2], &v[3],
                          &v[4], &v[5], &v[6], &packed, &axes, &nps, &scale, &unit,
                          &gyro_scale, &acc_o, &time_v, &temp_v, &gyro_o))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t k = v[1].len / (Py_ssize_t)sizeof(int64_t);
    Py_ssize_t n = time_v.len / (Py_ssize_t)sizeof(double);
    Py_ssize_t blocks = v[0].len / CWA_BLOCK;
    if (PyObject_GetBuffer(acc_o, &acc_v, PyBUF_WRITABLE | PyBUF_FORMAT | PyBUF_C_CONTIGUOUS) < 0)
        goto done;
    have_acc = 1;
    Py_ssize_t item = float_size(&acc_v);
    if (!holds_items(&v[2], k, (Py_ssize_t)sizeof(int64_t), "first_ns") ||
        !holds_items(&v[3], k, (Py_ssize_t)sizeof(int64_t), "count") ||
        !holds_items(&v[4], k, (Py_ssize_t)sizeof(int64_t), "pos") ||
        !holds(&v[5], k + 1, "anchor") || !holds(&v[6], k + 1, "temp") ||
        !holds(&temp_v, n, "temperature"))
        goto done;
    if (item == 0 || acc_v.len / item < 3 * n || (item == 4 && unit != 1.0)) {
        PyErr_SetString(PyExc_ValueError, "acc must be (n, 3) float64, or float32 in g");
        goto done;
    }
    if (!(packed || axes >= 3) || axes > 15 || nps < 1) {
        PyErr_SetString(PyExc_ValueError, "need packed samples or 3 to 15 axes, and nps >= 1");
        goto done;
    }
    if (gyro_o != Py_None) {
        if (PyObject_GetBuffer(gyro_o, &gyro_v, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
            goto done;
        have_gyro = 1;
        if (!holds(&gyro_v, 3 * n, "gyro") || packed || axes < 6) {
            if (!PyErr_Occurred())
                PyErr_SetString(PyExc_ValueError, "gyro needs 16-bit samples of 6 or 9 axes");
            goto done;
        }
    }
    const int64_t *idx = (const int64_t *)v[1].buf, *first = (const int64_t *)v[2].buf;
    const int64_t *count = (const int64_t *)v[3].buf, *pos = (const int64_t *)v[4].buf;
    const double *anchor = (const double *)v[5].buf, *temp = (const double *)v[6].buf;
    Py_ssize_t per_block = packed ? 120 : 240 / axes;
    for (Py_ssize_t b = 0; b < k; b++) {
        if (idx[b] < 0 || idx[b] >= blocks || count[b] < 0 || count[b] > per_block) {
            PyErr_Format(PyExc_ValueError, "block %zd: index %lld of %zd or count %lld of %zd",
                         b, (long long)idx[b], blocks, (long long)count[b], per_block);
            goto done;
        }
    }
    cwa_out L = {packed, axes, (int64_t)nps, scale, unit, gyro_scale, n,
                 item == 4 ? (float *)acc_v.buf : NULL, item == 8 ? (double *)acc_v.buf : NULL,
                 (double *)time_v.buf, (double *)temp_v.buf,
                 have_gyro ? (double *)gyro_v.buf : NULL};
    const unsigned char *raw = (const unsigned char *)v[0].buf;

    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t b = 0; b < k; b++) {
        int64_t p = pos[b];
        int64_t j0 = p < 0 ? -p : 0, j1 = count[b] < n - p ? count[b] : n - p;
        if (j0 < j1)
            cwa_block(&L, raw + (size_t)idx[b] * CWA_BLOCK, first[b], (Py_ssize_t)j0,
                      (Py_ssize_t)j1, (Py_ssize_t)(p + j0), anchor[b], anchor[b + 1], temp[b],
                      temp[b + 1]);
    }
    Py_END_ALLOW_THREADS

    result = Py_NewRef(Py_None);
done:
    for (int i = 0; i < 7; i++)
        PyBuffer_Release(&v[i]);
    PyBuffer_Release(&time_v);
    PyBuffer_Release(&temp_v);
    if (have_acc)
        PyBuffer_Release(&acc_v);
    if (have_gyro)
        PyBuffer_Release(&gyro_v);
    return result;
}

/* cwa_stats(raw, idx, first_ns, count, begin, anchor, temp, packed, axes, nps, scale, size,
 *           g_a, g_z, tail, flush, carry_in, carry_out, mean, m2, lo, hi, t0, tl, tmean)
 *     -> rows
 *
 * The detector's block sums straight from .cwa blocks, with no array of samples: what
 * cwa_decode (acc in float32 g, time, temperature) followed by block_stats and block_mean
 * give, to the bit (the same operations in the same order on each sample's values).
 * The k valid blocks raw[idx[b]] (idx, first_ns, count, begin: k int64, begin the sample
 * number of each block's first sample in the recording, consecutive; anchor, temp: k + 1
 * float64, as cwa_decode's) hold the samples [B0, B1) = [begin[0], begin[k-1] + count[k-1]).
 * Detector block g holds the samples [g * size, (g + 1) * size). For every g in [g_a, g_z)
 * (which must end in [B0, B1]) the block's mean, m2, lo, hi (3 float64 each, as
 * block_stats), the time of its first and last sample (t0, tl) and the mean of its finite
 * temperatures (tmean) go to row g - g_a of the outputs. A block begun before B0 continues
 * the partial sums `carry_in` (CWA_CARRY float64, from the call that read the samples
 * before); with `tail`, the samples from max(g_z * size, B0) to B1 are summed into
 * `carry_out`, and with `flush` those partial sums (when they hold samples) are a row of
 * their own (g - g_a = g_z - g_a: the recording's last, short block). Returns the rows
 * written.
 */
#define CWA_CARRY 20  /* n, t0, tl, temperature sum and count, then ref, s1, s2, mn, mx x 3 */

static inline void
carry_put(double *const out[4], const double *S, Py_ssize_t r, double *t0, double *tl,
          double *tmean)
{
    for (int j = 0; j < 3; j++) {
        const double *a = S + 5 + 5 * j;
        put_stats(out, 3 * r + j, S[0], a[0], a[1], a[2], a[3], a[4]);
    }
    t0[r] = S[1];
    tl[r] = S[2];
    tmean[r] = S[4] ? S[3] / S[4] : NAN;
}

static PyObject *
cwa_stats(PyObject *self, PyObject *args)
{
    Py_buffer v[7], cin_v, cout_v, o[7];
    int packed, axes, tail, flush;
    long long nps;
    double scale;
    Py_ssize_t size, g_a, g_z;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*iiLdnnnppy*w*w*w*w*w*w*w*w*", &v[0], &v[1],
                          &v[2], &v[3], &v[4], &v[5], &v[6], &packed, &axes, &nps, &scale,
                          &size, &g_a, &g_z, &tail, &flush, &cin_v, &cout_v, &o[0], &o[1],
                          &o[2], &o[3], &o[4], &o[5], &o[6]))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t k = v[1].len / (Py_ssize_t)sizeof(int64_t);
    Py_ssize_t blocks = v[0].len / CWA_BLOCK;
    if (!holds_items(&v[2], k, (Py_ssize_t)sizeof(int64_t), "first_ns") ||
        !holds_items(&v[3], k, (Py_ssize_t)sizeof(int64_t), "count") ||
        !holds_items(&v[4], k, (Py_ssize_t)sizeof(int64_t), "begin") ||
        !holds(&v[5], k + 1, "anchor") || !holds(&v[6], k + 1, "temp") ||
        !holds(&cin_v, CWA_CARRY, "carry_in") || !holds(&cout_v, CWA_CARRY, "carry_out"))
        goto done;
    if (k < 1 || size < 1 || g_a < 0 || g_z < g_a || !(packed || axes >= 3) || axes > 15 ||
        nps < 1) {
        PyErr_SetString(PyExc_ValueError, "need k >= 1 blocks, size >= 1, 0 <= g_a <= g_z, "
                        "packed samples or 3 to 15 axes, and nps >= 1");
        goto done;
    }
    const int64_t *idx = (const int64_t *)v[1].buf, *first = (const int64_t *)v[2].buf;
    const int64_t *count = (const int64_t *)v[3].buf, *begin = (const int64_t *)v[4].buf;
    const double *anchor = (const double *)v[5].buf, *temp = (const double *)v[6].buf;
    Py_ssize_t per_block = packed ? 120 : 240 / axes;
    for (Py_ssize_t b = 0; b < k; b++) {
        if (idx[b] < 0 || idx[b] >= blocks || count[b] < 0 || count[b] > per_block ||
            begin[b] < 0 || (b && begin[b] != begin[b - 1] + count[b - 1])) {
            PyErr_Format(PyExc_ValueError, "block %zd: index %lld of %zd, count %lld of %zd "
                         "or first sample %lld out of place", b, (long long)idx[b], blocks,
                         (long long)count[b], per_block, (long long)begin[b]);
            goto done;
        }
    }
    const int64_t B0 = begin[0], B1 = begin[k - 1] + count[k - 1];
    if (g_z > (PY_SSIZE_T_MAX - 1) / size || (int64_t)g_z * size > B1 ||
        (g_z > g_a && (int64_t)(g_a + 1) * size <= B0) || (!tail && flush)) {
        PyErr_SetString(PyExc_ValueError, "blocks [g_a, g_z) must end within the samples; "
                        "flush needs tail");
        goto done;
    }
    Py_ssize_t rows = g_z - g_a + (flush ? 1 : 0);
    if (!holds_block_rows(o, 3, rows, "t0, tl and tmean"))
        goto done;
    const double *cin = (const double *)cin_v.buf;
    double *cout = (double *)cout_v.buf;
    double *const out[4] = {(double *)o[0].buf, (double *)o[1].buf, (double *)o[2].buf,
                            (double *)o[3].buf};
    double *t0o = (double *)o[4].buf, *tlo = (double *)o[5].buf, *tmo = (double *)o[6].buf;
    const int64_t s_lo = g_z > g_a ? ((int64_t)g_a * size > B0 ? (int64_t)g_a * size : B0)
                                   : ((int64_t)g_z * size > B0 ? (int64_t)g_z * size : B0);
    const int64_t s_hi = tail ? B1 : (int64_t)g_z * size;
    double S[CWA_CARRY];
    if (s_lo % size != 0) {  /* a block begun before: its partial sums */
        if (cin[0] != (double)(s_lo % size)) {
            PyErr_Format(PyExc_ValueError, "carry_in holds %g samples, the block before "
                         "sample %lld has %lld", cin[0], (long long)s_lo,
                         (long long)(s_lo % size));
            goto done;
        }
        memcpy(S, cin, sizeof S);
    } else {
        memset(S, 0, sizeof S);
    }
    Py_ssize_t emitted = 0;

    Py_BEGIN_ALLOW_THREADS
    /* the first block holding sample s_lo */
    Py_ssize_t lo_b = 0, hi_b = k - 1;
    while (lo_b < hi_b) {
        Py_ssize_t mid = lo_b + (hi_b - lo_b) / 2;
        if (begin[mid] + count[mid] <= s_lo)
            lo_b = mid + 1;
        else
            hi_b = mid;
    }
    const int first_axis = axes >= 6 ? 3 : 0;
    const size_t step = packed ? 4 : 2 * (size_t)axes;
    const float fscale = (float)scale;
    int64_t s = s_lo;
    /* samples left in the block being summed; its row */
    int64_t left = size - s_lo % size;
    Py_ssize_t row = (Py_ssize_t)(s_lo / size - g_a);
    int64_t n = (int64_t)S[0], tc = (int64_t)S[4];  /* counts: integers (exact in the carry) */
    double ts = S[3];
    double ref[3], s1[3], s2[3], mn[3], mx[3];
    for (int a = 0; a < 3; a++) {
        const double *A = S + 5 + 5 * a;
        ref[a] = A[0], s1[a] = A[1], s2[a] = A[2], mn[a] = A[3], mx[a] = A[4];
    }
    for (Py_ssize_t c = lo_b; c < k && s < s_hi; c++) {
        const int64_t j0 = s - begin[c];
        const int64_t j1 = s_hi - begin[c] < count[c] ? s_hi - begin[c] : count[c];
        if (j0 >= j1)
            continue;
        const unsigned char *smp = (const unsigned char *)v[0].buf + (size_t)idx[c] * CWA_BLOCK
                                   + 30;
        const double a0 = anchor[c], a1 = anchor[c + 1], tt0 = temp[c], tt1 = temp[c + 1];
        const double slope = isnan(a1) ? 0.0 : (tt1 - tt0) / (a1 - a0);
        /* slope * (t - a0) + tt0 is tt0 itself where the slope is 0 and t finite (the
         * product is a zero, tt0 + a zero is tt0 unless tt0 is -0.0) */
        const int flat = slope == 0.0 && tt0 != 0.0;
        const int good = isfinite(tt0);
        const int64_t f0 = first[c];
#if defined(__SSE2__)
        if (!packed) {  /* x and y in one vector, z beside: the same operations, lane by lane */
            const __m128 fs4 = _mm_set1_ps(fscale);
            __m128d rxy = _mm_loadu_pd(ref), s1xy = _mm_loadu_pd(s1), s2xy = _mm_loadu_pd(s2);
            __m128d mnxy = _mm_loadu_pd(mn), mxxy = _mm_loadu_pd(mx);
            double rz = ref[2], s1z = s1[2], s2z = s2[2], mnz = mn[2], mxz = mx[2];
            for (int64_t j = j0; j < j1; j++, s++) {
                /* 4 int16 from the sample's x (the 4th lies in the block: never used) */
                __m128i w = _mm_loadl_epi64((const __m128i *)(smp + step * j + 2 * first_axis));
                __m128 f = _mm_mul_ps(_mm_cvtepi32_ps(_mm_srai_epi32(_mm_unpacklo_epi16(w, w),
                                                                     16)), fs4);
                __m128d xy = _mm_cvtps_pd(f);
                double z = (double)_mm_cvtss_f32(_mm_movehl_ps(f, f));
                if (n == 0) {
                    S[1] = (double)(f0 + j * nps) / 1e9;
                    ts = 0.0, tc = 0;
                    rxy = mnxy = mxxy = xy;
                    s1xy = s2xy = _mm_setzero_pd();
                    rz = mnz = mxz = z;
                    s1z = s2z = 0.0;
                }
                __m128d d = _mm_sub_pd(xy, rxy);
                s1xy = _mm_add_pd(s1xy, d);
                s2xy = _mm_add_pd(s2xy, _mm_mul_pd(d, d));
                mnxy = _mm_min_pd(xy, mnxy);  /* xy < mn ? xy : mn, per lane */
                mxxy = _mm_max_pd(xy, mxxy);
                double dz = z - rz;
                s1z += dz;
                s2z += dz * dz;
                mnz = z < mnz ? z : mnz;
                mxz = z > mxz ? z : mxz;
                if (flat) {
                    if (good) {
                        ts += tt0;
                        tc++;
                    }
                } else {
                    double t = (double)(f0 + j * nps) / 1e9, tv = slope * (t - a0) + tt0;
                    if (isfinite(tv)) {
                        ts += tv;
                        tc++;
                    }
                }
                n++;
                if (--left == 0) {
                    _mm_storeu_pd(ref, rxy), _mm_storeu_pd(s1, s1xy), _mm_storeu_pd(s2, s2xy);
                    _mm_storeu_pd(mn, mnxy), _mm_storeu_pd(mx, mxxy);
                    ref[2] = rz, s1[2] = s1z, s2[2] = s2z, mn[2] = mnz, mx[2] = mxz;
                    S[0] = (double)n, S[2] = (double)(f0 + j * nps) / 1e9;
                    S[3] = ts, S[4] = (double)tc;
                    for (int a = 0; a < 3; a++) {
                        double *A = S + 5 + 5 * a;
                        A[0] = ref[a], A[1] = s1[a], A[2] = s2[a], A[3] = mn[a], A[4] = mx[a];
                    }
                    carry_put(out, S, row++, t0o, tlo, tmo);
                    emitted++;
                    n = 0;
                    left = size;
                }
            }
            _mm_storeu_pd(ref, rxy), _mm_storeu_pd(s1, s1xy), _mm_storeu_pd(s2, s2xy);
            _mm_storeu_pd(mn, mnxy), _mm_storeu_pd(mx, mxxy);
            ref[2] = rz, s1[2] = s1z, s2[2] = s2z, mn[2] = mnz, mx[2] = mxz;
        } else
#endif
        for (int64_t j = j0; j < j1; j++, s++) {
            float x[3];
            if (packed) {
                uint32_t w = le32(smp + 4 * j), e = w >> 30;
                for (int a = 0; a < 3; a++) {
                    int32_t q = (int32_t)((w >> (10 * a)) & 0x3FF);
                    x[a] = (float)((q >= 0x200 ? q - 0x400 : q) * (1 << e)) * fscale;
                }
            } else {
                for (int a = 0; a < 3; a++)
                    x[a] = (float)i16le(smp + step * j + 2 * (first_axis + a)) * fscale;
            }
            if (n == 0) {
                S[1] = (double)(f0 + j * nps) / 1e9;
                ts = 0.0, tc = 0;
                for (int a = 0; a < 3; a++) {
                    ref[a] = mn[a] = mx[a] = (double)x[a];
                    s1[a] = s2[a] = 0.0;
                }
            }
            for (int a = 0; a < 3; a++) {
                double xv = (double)x[a], d = xv - ref[a];
                s1[a] += d;
                s2[a] += d * d;
                mn[a] = xv < mn[a] ? xv : mn[a];
                mx[a] = xv > mx[a] ? xv : mx[a];
            }
            if (flat) {
                if (good) {
                    ts += tt0;
                    tc++;
                }
            } else {
                double t = (double)(f0 + j * nps) / 1e9, tv = slope * (t - a0) + tt0;
                if (isfinite(tv)) {
                    ts += tv;
                    tc++;
                }
            }
            n++;
            if (--left == 0) {
                S[0] = (double)n, S[2] = (double)(f0 + j * nps) / 1e9;
                S[3] = ts, S[4] = (double)tc;
                for (int a = 0; a < 3; a++) {
                    double *A = S + 5 + 5 * a;
                    A[0] = ref[a], A[1] = s1[a], A[2] = s2[a], A[3] = mn[a], A[4] = mx[a];
                }
                carry_put(out, S, row++, t0o, tlo, tmo);
                emitted++;
                n = 0;
                left = size;
            }
        }
        if (n > 0 && s == s_hi)  /* the last sample summed: the partial block's end */
            S[2] = (double)(f0 + (j1 - 1) * nps) / 1e9;
    }
    S[0] = (double)n, S[3] = ts, S[4] = (double)tc;
    for (int a = 0; a < 3; a++) {
        double *A = S + 5 + 5 * a;
        A[0] = ref[a], A[1] = s1[a], A[2] = s2[a], A[3] = mn[a], A[4] = mx[a];
    }
    if (tail) {
        if (flush && S[0] > 0.0) {
            carry_put(out, S, g_z - g_a, t0o, tlo, tmo);
            emitted++;
            S[0] = 0.0;
        }
        memcpy(cout, S, sizeof S);
    }
    Py_END_ALLOW_THREADS

    result = PyLong_FromSsize_t(emitted);
done:
    for (int i = 0; i < 7; i++) {
        PyBuffer_Release(&v[i]);
        PyBuffer_Release(&o[i]);
    }
    PyBuffer_Release(&cin_v);
    PyBuffer_Release(&cout_v);
    return result;
}

/* ---------------------------------------------------------------------------------------
 * GENEActiv .bin pages: text, 10 lines a page ("Recorded Data", "Device Unique Serial
 * Code:", "Sequence Number:", "Page Time:YYYY-MM-DD HH:MM:SS:mmm", "Unassigned:",
 * "Temperature:", "Battery voltage:", "Device Status:", "Measurement Frequency:" and 300
 * samples of 12 hex digits). bin_pages parses a batch of pages in the usual layout as
 * `accelcal.io._geneactiv_pages._parse_regular` does (the reference), or says it cannot;
 * bin_samples turns the hex-decoded samples into g as `accelcal.io.geneactiv` does.
 */
#define BIN_HEX 3600 /* hex digits of a page's data line */
#define BIN_LINES 10

/* ASCII byte -> hex digit value, 0x80 for a byte that is not one (filled on import). */
static unsigned char hex_table[256];

static void
fill_hex_table(void)
{
    memset(hex_table, 0x80, sizeof hex_table);
    for (int i = 0; i < 10; i++)
        hex_table['0' + i] = (unsigned char)i;
    for (int i = 0; i < 6; i++)
        hex_table['a' + i] = hex_table['A' + i] = (unsigned char)(10 + i);
}

static inline int
starts(const unsigned char *s, Py_ssize_t n, const char *prefix)
{
    size_t m = strlen(prefix);
    return (size_t)n >= m && memcmp(s, prefix, m) == 0;
}

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
/* Eight ASCII characters at a time (a little-endian word: s[0] in the low byte). In each
 * byte, 0x80 where lo <= c <= hi, for bytes below 0x80 (no carry crosses a byte). */
#define ONES 0x0101010101010101ULL
#define HIGH 0x8080808080808080ULL

static inline uint64_t
in_range(uint64_t x, unsigned lo, unsigned hi)
{
    return (x + ONES * (0x80 - lo)) & ~(x + ONES * (0x7F - hi)) & HIGH;
}

/* Whether the BIN_HEX characters at s are all hex digits; when out is not NULL, their
 * values two digits a byte (the first digit in the high half), as bytes.fromhex. */
static int
hex_line(const unsigned char *s, unsigned char *out)
{
    uint64_t bad = 0;
    for (int j = 0; j < BIN_HEX; j += 8) {
        uint64_t x;
        memcpy(&x, s + j, 8);
        uint64_t digit = in_range(x, '0', '9'), letter = in_range(x | ONES * 0x20, 'a', 'f');
        bad |= (x & HIGH) | ((digit | letter) ^ HIGH);
        if (out != NULL) {
            /* a digit's value is its low half; a letter's, its low half + 9 */
            uint64_t v = (x & ONES * 0x0F) + (letter >> 7) * 9;
            uint64_t w = (v & 0x00FF00FF00FF00FFULL) << 4 | (v >> 8 & 0x00FF00FF00FF00FFULL);
            w = (w | w >> 8) & 0x0000FFFF0000FFFFULL;
            uint32_t four = (uint32_t)(w | w >> 16);
            memcpy(out + j / 2, &four, 4);
        }
    }
    return bad == 0;
}
#else
static int
hex_line(const unsigned char *s, unsigned char *out)
{
    unsigned bad = 0;
    for (int j = 0; j < BIN_HEX; j += 2) {
        unsigned hi = hex_table[s[j]], lo = hex_table[s[j + 1]];
        bad |= hi | lo;
        if (out != NULL)
            out[j / 2] = (unsigned char)(hi << 4 | lo);
    }
    return !(bad & 0x80);
}
#endif

/* A number of the strict form -?[0-9]+(.[0-9]*)? then at most one '\r', as float() reads
 * it (both round correctly); 0 for anything else (float() may still read it: the caller
 * then asks the reference) and for a value that is not finite. */
static int
strict_number(const unsigned char *s, Py_ssize_t n, double *out)
{
    char buf[64];
    if (n > 0 && s[n - 1] == '\r')
        n--;
    if (n <= 0 || n >= (Py_ssize_t)sizeof buf)
        return 0;
    Py_ssize_t i = s[0] == '-', digits = 0;
    for (; i < n && s[i] >= '0' && s[i] <= '9'; i++)
        digits++;
    if (digits == 0)
        return 0;
    if (i < n && s[i] == '.')
        for (i++; i < n && s[i] >= '0' && s[i] <= '9'; i++)
            ;
    if (i != n)
        return 0;
    memcpy(buf, s, (size_t)n);
    buf[n] = '\0';
    *out = strtod(buf, NULL);
    return isfinite(*out);
}

/* "Page Time:" + the 23 characters of YYYY-MM-DD HH:MM:SS:mmm (+ '\r' when cr) as ns
 * since 1970; 0 when it is not a date in that layout. */
static int
page_time(const unsigned char *s, Py_ssize_t n, int cr, int64_t *ns)
{
    static const char layout[] = "0000-00-00 00:00:00:000";
    static const int dim[13] = {31, 31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
    if (n != 10 + 23 + cr || !starts(s, n, "Page Time:") || (cr && s[n - 1] != '\r'))
        return 0;
    const unsigned char *d = s + 10;
    for (int i = 0; i < 23; i++) {
        if (layout[i] == '0' ? !(d[i] >= '0' && d[i] <= '9') : d[i] != layout[i])
            return 0;
    }
#define NUM2(i) ((int64_t)(d[i] - '0') * 10 + (d[(i) + 1] - '0'))
    int64_t year = NUM2(0) * 100 + NUM2(2), month = NUM2(5), day = NUM2(8);
    int64_t hour = NUM2(11), minute = NUM2(14), second = NUM2(17);
    int64_t milli = (int64_t)(d[20] - '0') * 100 + NUM2(21);
#undef NUM2
    int leap = year % 4 == 0 && (year % 100 != 0 || year % 400 == 0);
    if (year < 1 || month < 1 || month > 12 || day < 1 ||
        day > dim[month] + (month == 2 && leap) || hour >= 24 || minute >= 60 || second >= 60)
        return 0;
    int64_t y = year - (month <= 2), era = y / 400, yoe = y - era * 400;
    int64_t mp = month > 2 ? month - 3 : month + 9;
    int64_t doe = yoe * 365 + yoe / 4 - yoe / 100 + (153 * mp + 2) / 5 + day - 1;
    int64_t sec = (era * 146097 + doe - 719468) * 86400 + hour * 3600 + minute * 60 + second;
    *ns = sec * 1000000000 + milli * 1000000;
    return 1;
}

/* The pages of text[0:len] in the usual layout: -1 when anything departs from it. */
static Py_ssize_t
bin_parse(const unsigned char *text, Py_ssize_t len, Py_ssize_t cap, int64_t *page_ns,
          double *temp, double *freq, unsigned char *data)
{
    static const char *const fixed[BIN_LINES] = {
        NULL, "Device Unique Serial Code:", "Sequence Number:", NULL, "Unassigned:", NULL,
        "Battery voltage:", "Device Status:", NULL, NULL};
    if (len > 0 && text[len - 1] == '\n')
        len--; /* split(b"\n") then the empty last line dropped */
    Py_ssize_t pos = 0, line = 0, k = 0;
    int cr = -1;
    while (1) {
        const unsigned char *s = text + pos;
        const unsigned char *nl = memchr(s, '\n', (size_t)(len - pos));
        Py_ssize_t n = nl ? nl - s : len - pos;
        int i = (int)(line % BIN_LINES);
        if (i == 0) {
            if (cr < 0) {
                cr = (int)(n - 13);
                if (cr != 0 && cr != 1)
                    return -1;
            }
            if (n != 13 + cr || memcmp(s, "Recorded Data", 13) != 0 || (cr && s[13] != '\r'))
                return -1;
            if (k >= cap)
                return -1;
        } else if (fixed[i] != NULL) {
            if (!starts(s, n, fixed[i]))
                return -1;
        } else if (i == 3) {
            if (!page_time(s, n, cr, &page_ns[k]))
                return -1;
        } else if (i == 5) {
            if (!starts(s, n, "Temperature:") || !strict_number(s + 12, n - 12, &temp[k]))
                return -1;
        } else if (i == 8) {
            if (!starts(s, n, "Measurement Frequency:") ||
                !strict_number(s + 22, n - 22, &freq[k]))
                return -1;
        } else { /* i == 9: the data line */
            if (n != BIN_HEX + cr || (cr && s[BIN_HEX] != '\r'))
                return -1;
            if (!hex_line(s, data != NULL ? data + (size_t)k * (BIN_HEX / 2) : NULL))
                return -1;
            k++;
        }
        line++;
        if (nl == NULL)
            break;
        pos += n + 1;
    }
    return line % BIN_LINES == 0 ? k : -1;
}

/* bin_pages(text, page_ns, temp, freq, data) -> k
 *
 * The k pages of `text` (bytes starting at a "Recorded Data" line) when every one has the
 * 10 lines of the usual layout, with the same line ends throughout, a page time that is a
 * date, a temperature and a frequency that are finite numbers of the form -?d+(.d*)? and
 * 3600 hex digits of data: their page times (int64 ns since 1970), temperatures and
 * frequencies (float64, as float() reads them), and, when `data` is not None, their
 * samples hex-decoded (1800 bytes a page). Returns -1 when anything departs from that
 * layout (then the reference parser decides) and when the outputs hold fewer pages.
 */
static PyObject *
bin_pages(PyObject *self, PyObject *args)
{
    Py_buffer text_v, ns_v, temp_v, freq_v, data_v = {0};
    PyObject *data_o;
    if (!PyArg_ParseTuple(args, "y*w*w*w*O", &text_v, &ns_v, &temp_v, &freq_v, &data_o))
        return NULL;
    PyObject *result = NULL;
    int have_data = 0;
    Py_ssize_t cap = ns_v.len / (Py_ssize_t)sizeof(int64_t);
    if (!holds(&temp_v, cap, "temp") || !holds(&freq_v, cap, "freq"))
        goto done;
    if (data_o != Py_None) {
        if (PyObject_GetBuffer(data_o, &data_v, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
            goto done;
        have_data = 1;
        if (!holds_items(&data_v, cap, BIN_HEX / 2, "data"))
            goto done;
    }
    Py_ssize_t k;
    Py_BEGIN_ALLOW_THREADS
    k = bin_parse((const unsigned char *)text_v.buf, text_v.len, cap, (int64_t *)ns_v.buf,
                  (double *)temp_v.buf, (double *)freq_v.buf,
                  have_data ? (unsigned char *)data_v.buf : NULL);
    Py_END_ALLOW_THREADS
    result = PyLong_FromSsize_t(k);
done:
    PyBuffer_Release(&text_v);
    PyBuffer_Release(&ns_v);
    PyBuffer_Release(&temp_v);
    PyBuffer_Release(&freq_v);
    if (have_data)
        PyBuffer_Release(&data_v);
    return result;
}

/* bin_samples(data, n, gain, offset, out)
 *
 * n samples of 6 bytes (x, y, z as 12-bit two's complement, most significant first, then
 * light and button) into out ((n, 3) float32): (raw * 100 - offset) / gain per axis, each
 * step in float32 as numpy does it (gain, offset: 3 float64 holding float32 values).
 */
static PyObject *
bin_samples(PyObject *self, PyObject *args)
{
    Py_buffer data_v, gain_v, off_v, out_v;
    Py_ssize_t n;
    if (!PyArg_ParseTuple(args, "y*ny*y*w*", &data_v, &n, &gain_v, &off_v, &out_v))
        return NULL;
    PyObject *result = NULL;
    if (!holds_items(&data_v, n, 6, "data") || !holds(&gain_v, 3, "gain") ||
        !holds(&off_v, 3, "offset") || !holds_items(&out_v, 3 * n, (Py_ssize_t)sizeof(float),
                                                     "out"))
        goto done;
    const unsigned char *b = (const unsigned char *)data_v.buf;
    const double *g = (const double *)gain_v.buf, *o = (const double *)off_v.buf;
    const float gain[3] = {(float)g[0], (float)g[1], (float)g[2]};
    const float off[3] = {(float)o[0], (float)o[1], (float)o[2]};
    float *out = (float *)out_v.buf;

    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++, b += 6) {
        int v[3] = {(b[0] << 4) | (b[1] >> 4), ((b[1] & 0x0F) << 8) | b[2],
                    (b[3] << 4) | (b[4] >> 4)};
        for (int a = 0; a < 3; a++) {
            int x = v[a] - ((v[a] & 0x800) << 1);
            float f = (float)x * 100.0f;
            f = f - off[a];
            out[3 * i + a] = f / gain[a];
        }
    }
    Py_END_ALLOW_THREADS

    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&data_v);
    PyBuffer_Release(&gain_v);
    PyBuffer_Release(&off_v);
    PyBuffer_Release(&out_v);
    return result;
}

/* ---------------------------------------------------------------------------------------
 * ActiGraph log.bin records: 0x1E, type, u32 LE Unix seconds, u16 LE payload size, the
 * payload, a checksum byte. gt3x_starts finds the records of a buffer as
 * `accelcal.io._gt3x_log._record_starts` does (the reference); gt3x_activity decodes the
 * 12-bit samples of ACTIVITY records as `accelcal.io._gt3x_decode._decode_activity`.
 */

/* gt3x_starts(buf, out) -> m
 *
 * The offsets (int64) of the whole records of buf, one after the other from offset 0,
 * then the offset of the first record that is not whole (its header or its payload runs
 * past the end): m values in out, which must hold len(buf) // 9 + 1.
 */
static PyObject *
gt3x_starts(PyObject *self, PyObject *args)
{
    Py_buffer buf_v, out_v;
    if (!PyArg_ParseTuple(args, "y*w*", &buf_v, &out_v))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = buf_v.len;
    if (!holds_items(&out_v, n / 9 + 1, (Py_ssize_t)sizeof(int64_t), "out"))
        goto done;
    const unsigned char *b = (const unsigned char *)buf_v.buf;
    int64_t *out = (int64_t *)out_v.buf;
    Py_ssize_t m = 0, pos = 0;

    Py_BEGIN_ALLOW_THREADS
    while (pos + 8 <= n) {
        Py_ssize_t stop = pos + 9 + (b[pos + 6] | (b[pos + 7] << 8));
        if (stop > n)
            break;
        out[m++] = pos;
        pos = stop;
    }
    out[m++] = pos;
    Py_END_ALLOW_THREADS

    result = PyLong_FromSsize_t(m);
done:
    PyBuffer_Release(&buf_v);
    PyBuffer_Release(&out_v);
    return result;
}

/* gt3x_activity(data, pos, n, scale, out)
 *
 * The samples of k ACTIVITY records: record r's payload starts at data[pos[r] + 8] and
 * holds n[r] samples of 36 bits (12-bit two's complement Y, X, Z, most significant bit
 * first), written in turn to out ((sum n, 3) float32) as X, Y, Z in g: float32(v) /
 * scale[r] (float32), as numpy divides them.
 */
static PyObject *
gt3x_activity(PyObject *self, PyObject *args)
{
    Py_buffer data_v, pos_v, n_v, scale_v, out_v;
    if (!PyArg_ParseTuple(args, "y*y*y*y*w*", &data_v, &pos_v, &n_v, &scale_v, &out_v))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t k = pos_v.len / (Py_ssize_t)sizeof(int64_t);
    if (!holds_items(&n_v, k, (Py_ssize_t)sizeof(int64_t), "n") ||
        !holds_items(&scale_v, k, (Py_ssize_t)sizeof(float), "scale"))
        goto done;
    const unsigned char *data = (const unsigned char *)data_v.buf;
    const int64_t *pos = (const int64_t *)pos_v.buf, *n = (const int64_t *)n_v.buf;
    const float *scale = (const float *)scale_v.buf;
    Py_ssize_t total = 0;
    for (Py_ssize_t r = 0; r < k; r++) {
        /* the bytes of n samples, ceil(4.5 n), must lie in data */
        if (n[r] < 0 || pos[r] < 0 || n[r] > data_v.len ||
            pos[r] > data_v.len - 8 - (9 * n[r] + 1) / 2) {
            PyErr_Format(PyExc_ValueError, "record %zd: %lld samples at %lld run past the "
                         "%zd bytes of data", r, (long long)n[r], (long long)pos[r],
                         data_v.len);
            goto done;
        }
        total += (Py_ssize_t)n[r];
    }
    if (!holds_items(&out_v, 3 * total, (Py_ssize_t)sizeof(float), "out"))
        goto done;
    float *out = (float *)out_v.buf;

    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < k; r++) {
        const unsigned char *p = data + pos[r] + 8;
        const float s = scale[r];
        for (int64_t j = 0; j < n[r]; j++, out += 3) {
            int v[3];
            for (int a = 0; a < 3; a++) {
                int64_t q = 3 * j + a; /* the q-th 12-bit value: bits 12q .. 12q + 11 */
                const unsigned char *t = p + 3 * (q >> 1);
                int x = q & 1 ? ((t[1] & 0x0F) << 8) | t[2] : (t[0] << 4) | (t[1] >> 4);
                v[a] = x > 2047 ? x - 4096 : x;
            }
            out[0] = (float)v[1] / s;
            out[1] = (float)v[0] / s;
            out[2] = (float)v[2] / s;
        }
    }
    Py_END_ALLOW_THREADS

    result = Py_NewRef(Py_None);
done:
    PyBuffer_Release(&data_v);
    PyBuffer_Release(&pos_v);
    PyBuffer_Release(&n_v);
    PyBuffer_Release(&scale_v);
    PyBuffer_Release(&out_v);
    return result;
}

/* The samples of the block carried in (carry[0]): -1, with the error set, unless a whole
 * number below the block's `size` (gt3x_stats, bin_stats). */
static int64_t
carried_samples(const double *S, Py_ssize_t size)
{
    if (!(S[0] >= 0.0 && S[0] < (double)size && S[0] == floor(S[0]))) {
        PyErr_Format(PyExc_ValueError, "carry holds %g samples of a block of %zd", S[0], size);
        return -1;
    }
    return (int64_t)S[0];
}

/* The rows a batch of `total` samples (the carried ones included) fills: its whole blocks,
 * and its last part block when `flush`. */
static Py_ssize_t
batch_rows(int64_t total, Py_ssize_t size, int flush)
{
    return (Py_ssize_t)(total / size) + (flush && total % size ? 1 : 0);
}

/* A detector block summed sample by sample (gt3x_stats, bin_stats): what block_stats and
 * block_mean give of its samples, by the same operations in the same order. Its carry
 * (BLOCK_CARRY float64, as cwa_stats'): the samples, the times of the first and the last,
 * the sum and count of the finite temperatures, then ref, s1, s2, mn, mx of x, y and z. */
#define BLOCK_CARRY 20

typedef struct {
    int64_t n, tc;
    double t0, tl, ts, ref[3], s1[3], s2[3], mn[3], mx[3];
} block_acc;

static inline void
acc_load(block_acc *b, const double *S)
{
    b->n = (int64_t)S[0], b->t0 = S[1], b->tl = S[2], b->ts = S[3], b->tc = (int64_t)S[4];
    for (int a = 0; a < 3; a++) {
        const double *A = S + 5 + 5 * a;
        b->ref[a] = A[0], b->s1[a] = A[1], b->s2[a] = A[2], b->mn[a] = A[3], b->mx[a] = A[4];
    }
}

static inline void
acc_store(const block_acc *b, double *S)
{
    S[0] = (double)b->n, S[1] = b->t0, S[2] = b->tl, S[3] = b->ts, S[4] = (double)b->tc;
    for (int a = 0; a < 3; a++) {
        double *A = S + 5 + 5 * a;
        A[0] = b->ref[a], A[1] = b->s1[a], A[2] = b->s2[a], A[3] = b->mn[a], A[4] = b->mx[a];
    }
}

/* the sample (x, y, z) into the block (begun at time t0 when it is empty) */
static inline void
acc_add(block_acc *b, const double v[3], double t0)
{
    if (b->n == 0) {
        b->t0 = t0, b->ts = 0.0, b->tc = 0;
        for (int a = 0; a < 3; a++)
            b->ref[a] = b->mn[a] = b->mx[a] = v[a], b->s1[a] = b->s2[a] = 0.0;
    }
    for (int a = 0; a < 3; a++) {
        const double d = v[a] - b->ref[a];
        b->s1[a] += d;
        b->s2[a] += d * d;
        b->mn[a] = v[a] < b->mn[a] ? v[a] : b->mn[a];
        b->mx[a] = v[a] > b->mx[a] ? v[a] : b->mx[a];
    }
    b->n++;
}

/* the block as row `row` of the outputs (tmean: NULL for none), then empty */
static inline void
acc_emit(block_acc *b, double *const out[4], Py_ssize_t row, double *t0o, double *tlo,
         double *tmo)
{
    for (int a = 0; a < 3; a++)
        put_stats(out, 3 * row + a, (double)b->n, b->ref[a], b->s1[a], b->s2[a], b->mn[a],
                  b->mx[a]);
    t0o[row] = b->t0, tlo[row] = b->tl;
    if (tmo)
        tmo[row] = b->tc ? b->ts / (double)b->tc : NAN;
    b->n = 0;
}

/* gt3x_stats(data, pos, n, scale, start_ns, step, size, flush, carry, mean, m2, lo, hi, t0,
 *            tl) -> rows
 *
 * The detector's block sums straight from k ACTIVITY records, with no array of samples:
 * what gt3x_activity (float32 g) with the times of accelcal.io._gt3x_decode._activity_time
 * followed by block_stats give, to the bit (the same operations in the same order on each
 * sample's values). Record r's n[r] samples (payload at data[pos[r] + 8], as
 * gt3x_activity) run on from those summed before: detector blocks of `size` samples, each
 * begun in `carry` (BLOCK_CARRY float64, `block_acc`'s; zeroed for a new pass) and
 * written, once whole, to the next row of mean, m2, lo, hi (3 float64 each, as
 * block_stats) and t0, tl. Sample j of record r is at float64(start_ns[r] + u32(step[r] *
 * j)) / 1e9 s. With `flush`, a block begun is a (short) row of its own and the carry is
 * emptied. Returns the rows written.
 */

static PyObject *
gt3x_stats(PyObject *self, PyObject *args)
{
    Py_buffer data_v, pos_v, n_v, scale_v, start_v, step_v, carry_v, o[6];
    Py_ssize_t size;
    int flush;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*npw*w*w*w*w*w*w*", &data_v, &pos_v, &n_v,
                          &scale_v, &start_v, &step_v, &size, &flush, &carry_v, &o[0], &o[1],
                          &o[2], &o[3], &o[4], &o[5]))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t k = pos_v.len / (Py_ssize_t)sizeof(int64_t);
    if (!holds_items(&n_v, k, (Py_ssize_t)sizeof(int64_t), "n") ||
        !holds_items(&scale_v, k, (Py_ssize_t)sizeof(float), "scale") ||
        !holds_items(&start_v, k, (Py_ssize_t)sizeof(int64_t), "start_ns") ||
        !holds_items(&step_v, k, (Py_ssize_t)sizeof(int64_t), "step") ||
        !holds(&carry_v, BLOCK_CARRY, "carry"))
        goto done;
    if (size < 1) {
        PyErr_SetString(PyExc_ValueError, "need size >= 1");
        goto done;
    }
    const unsigned char *data = (const unsigned char *)data_v.buf;
    const int64_t *pos = (const int64_t *)pos_v.buf, *n = (const int64_t *)n_v.buf;
    const int64_t *start = (const int64_t *)start_v.buf, *step = (const int64_t *)step_v.buf;
    const float *scale = (const float *)scale_v.buf;
    double *S = (double *)carry_v.buf;
    int64_t total = carried_samples(S, size);
    if (total < 0)
        goto done;
    for (Py_ssize_t r = 0; r < k; r++) {
        if (n[r] < 0 || pos[r] < 0 || n[r] > data_v.len ||
            pos[r] > data_v.len - 8 - (9 * n[r] + 1) / 2) {
            PyErr_Format(PyExc_ValueError, "record %zd: %lld samples at %lld run past the "
                         "%zd bytes of data", r, (long long)n[r], (long long)pos[r],
                         data_v.len);
            goto done;
        }
        total += n[r];
    }
    Py_ssize_t rows = batch_rows(total, size, flush);
    if (!holds_block_rows(o, 2, rows, "t0 and tl"))
        goto done;
    double *const out[4] = {(double *)o[0].buf, (double *)o[1].buf, (double *)o[2].buf,
                            (double *)o[3].buf};
    double *t0o = (double *)o[4].buf, *tlo = (double *)o[5].buf;
    Py_ssize_t row = 0;

    /* every 12-bit value's float32(v) / scale, as double: computed once per scale (the
     * same division as gt3x_activity's), looked up per sample */
    double *table = PyMem_RawMalloc(4096 * sizeof(double));
    if (!table) {
        PyErr_NoMemory();
        goto done;
    }

    Py_BEGIN_ALLOW_THREADS
    block_acc blk;
    acc_load(&blk, S);
    float table_scale = NAN;
    for (Py_ssize_t r = 0; r < k; r++) {
        const unsigned char *p = data + pos[r] + 8;
        const float sc = scale[r];
        const uint32_t st = (uint32_t)step[r];
        const int64_t t_ns = start[r], m = n[r];
        if (!(sc == table_scale) || signbit(sc) != signbit(table_scale)) {
            for (int u = 0; u < 4096; u++)
                table[u] = (double)((float)(u > 2047 ? u - 4096 : u) / sc);
            table_scale = sc;
        }
        for (int64_t j = 0; j < m; j++) {
            /* sample j: 36 bits from bit 36 j, the 12-bit values Y, X, Z */
            const unsigned char *t = p + (9 * j >> 1);
            int uy, ux, uz;
            if (j & 1) {  /* starts at a half byte */
                uy = ((t[0] & 0x0F) << 8) | t[1];
                ux = (t[2] << 4) | (t[3] >> 4);
                uz = ((t[3] & 0x0F) << 8) | t[4];
            } else {
                uy = (t[0] << 4) | (t[1] >> 4);
                ux = ((t[1] & 0x0F) << 8) | t[2];
                uz = (t[3] << 4) | (t[4] >> 4);
            }
            const double v[3] = {table[ux], table[uy], table[uz]};
            acc_add(&blk, v, blk.n ? 0.0
                    : (double)(t_ns + (int64_t)(uint32_t)(st * (uint32_t)j)) / 1e9);
            if (blk.n == size) {
                blk.tl = (double)(t_ns + (int64_t)(uint32_t)(st * (uint32_t)j)) / 1e9;
                acc_emit(&blk, out, row++, t0o, tlo, NULL);
            }
        }
        if (blk.n && m)  /* the last sample so far of a block begun */
            blk.tl = (double)(t_ns + (int64_t)(uint32_t)(st * (uint32_t)(m - 1))) / 1e9;
    }
    if (flush && blk.n)
        acc_emit(&blk, out, row++, t0o, tlo, NULL);
    acc_store(&blk, S);
    Py_END_ALLOW_THREADS

    PyMem_RawFree(table);
    result = PyLong_FromSsize_t(row);
done:
    PyBuffer_Release(&data_v);
    PyBuffer_Release(&pos_v);
    PyBuffer_Release(&n_v);
    PyBuffer_Release(&scale_v);
    PyBuffer_Release(&start_v);
    PyBuffer_Release(&step_v);
    PyBuffer_Release(&carry_v);
    for (int i = 0; i < 6; i++)
        PyBuffer_Release(&o[i]);
    return result;
}

/* bin_stats(data, counts, page_ns, period_ns, gain, offset, xp, fp, size, flush, carry,
 *           mean, m2, lo, hi, t0, tl, tmean) -> rows
 *
 * The detector's block sums straight from k GENEActiv pages, with no array of samples:
 * what bin_samples (float32 g), the pages' sample times and np.interp of the temperature
 * anchors (xp, fp: sorted, float64) onto them, followed by block_stats and block_mean,
 * give, to the bit. Page r holds counts[r] samples (6 bytes each, from data[1800 r]),
 * sample i at float64(page_ns[r] + period_ns[r] i) / 1e9 s. The samples run on from those
 * summed before: detector blocks of `size` samples, each begun in `carry` (BLOCK_CARRY
 * float64, `block_acc`'s; zeroed for a new pass) and written, once whole, to the next row of mean, m2, lo, hi (3 float64 each,
 * as block_stats), t0, tl and tmean. With `flush`, a block begun is a (short) row of its
 * own and the carry is emptied. Returns the rows written.
 */

/* np.interp(x, xp, fp) for x at or after xp[*j] (j moves forward; -1: before xp[0]);
 * *slope is that of the stretch from xp[*j] (computed as numpy does, when j moves) */
static inline double
interp_forward(double x, const double *xp, const double *fp, Py_ssize_t len, Py_ssize_t *j,
               double *slope)
{
    if (len == 0)
        return NAN;
    if (len == 1)  /* numpy's answer for one anchor, whatever x */
        return fp[0];
    if (isnan(x))
        return x;
    if (*j >= 0 && x < xp[*j])  /* back in time (not from the callers): search afresh */
        *j = -1;
    if (*j + 1 < len && xp[*j + 1] <= x) {
        do
            (*j)++;
        while (*j + 1 < len && xp[*j + 1] <= x);
        if (*j + 1 < len)
            *slope = (fp[*j + 1] - fp[*j]) / (xp[*j + 1] - xp[*j]);
    }
    Py_ssize_t i = *j;
    if (i < 0)
        return fp[0];
    if (i == len - 1 || xp[i] == x)
        return fp[i];
    double r = *slope * (x - xp[i]) + fp[i];
    if (isnan(r)) {  /* as numpy: try the other end, then a flat stretch */
        r = *slope * (x - xp[i + 1]) + fp[i + 1];
        if (isnan(r) && fp[i] == fp[i + 1])
            r = fp[i];
    }
    return r;
}

static PyObject *
bin_stats(PyObject *self, PyObject *args)
{
    Py_buffer data_v, counts_v, page_v, period_v, gain_v, off_v, xp_v, fp_v, carry_v, o[7];
    Py_ssize_t size;
    int flush;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*npw*w*w*w*w*w*w*w*", &data_v, &counts_v,
                          &page_v, &period_v, &gain_v, &off_v, &xp_v, &fp_v, &size, &flush,
                          &carry_v, &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6]))
        return NULL;
    PyObject *result = NULL;
    double *table = NULL;
    Py_ssize_t k = counts_v.len / (Py_ssize_t)sizeof(int64_t);
    Py_ssize_t lenxp = xp_v.len / (Py_ssize_t)sizeof(double);
    if (!holds_items(&data_v, 1800 * k, 1, "data") ||
        !holds_items(&page_v, k, (Py_ssize_t)sizeof(int64_t), "page_ns") ||
        !holds_items(&period_v, k, (Py_ssize_t)sizeof(int64_t), "period_ns") ||
        !holds(&gain_v, 3, "gain") || !holds(&off_v, 3, "offset") ||
        !holds(&fp_v, lenxp, "fp") || !holds(&carry_v, BLOCK_CARRY, "carry"))
        goto done;
    if (size < 1) {
        PyErr_SetString(PyExc_ValueError, "need size >= 1");
        goto done;
    }
    const unsigned char *data = (const unsigned char *)data_v.buf;
    const int64_t *counts = (const int64_t *)counts_v.buf;
    const int64_t *page = (const int64_t *)page_v.buf, *period = (const int64_t *)period_v.buf;
    const double *xp = (const double *)xp_v.buf, *fp = (const double *)fp_v.buf;
    double *S = (double *)carry_v.buf;
    int64_t total = carried_samples(S, size);
    if (total < 0)
        goto done;
    for (Py_ssize_t r = 0; r < k; r++) {
        if (counts[r] < 0 || counts[r] > 300) {
            PyErr_Format(PyExc_ValueError, "page %zd: %lld samples of 300", r,
                         (long long)counts[r]);
            goto done;
        }
        total += counts[r];
    }
    Py_ssize_t rows = batch_rows(total, size, flush);
    if (!holds_block_rows(o, 3, rows, "t0, tl and tmean"))
        goto done;
    double *const out[4] = {(double *)o[0].buf, (double *)o[1].buf, (double *)o[2].buf,
                            (double *)o[3].buf};
    double *t0o = (double *)o[4].buf, *tlo = (double *)o[5].buf, *tmo = (double *)o[6].buf;
    /* every 12-bit value's (float32(v) * 100 - offset) / gain per axis, as bin_samples
     * computes it, as double: looked up per sample */
    table = PyMem_RawMalloc(3 * 4096 * sizeof(double));
    if (!table) {
        PyErr_NoMemory();
        goto done;
    }
    const double *g = (const double *)gain_v.buf, *of = (const double *)off_v.buf;
    for (int a = 0; a < 3; a++) {
        const float gain = (float)g[a], off = (float)of[a];
        for (int u = 0; u < 4096; u++) {
            int x = u - ((u & 0x800) << 1);
            float f = (float)x * 100.0f;
            f = f - off;
            table[4096 * a + u] = (double)(f / gain);
        }
    }
    Py_ssize_t row = 0;

    Py_BEGIN_ALLOW_THREADS
    block_acc blk;
    acc_load(&blk, S);
    Py_ssize_t j = -1;  /* the anchor at or before the sample, and the slope after it */
    double slope = NAN;
    for (Py_ssize_t r = 0; r < k; r++) {
        const unsigned char *b = data + 1800 * r;
        for (int64_t i = 0; i < counts[r]; i++, b += 6) {
            const double v[3] = {table[(b[0] << 4) | (b[1] >> 4)],
                                 table[4096 + (((b[1] & 0x0F) << 8) | b[2])],
                                 table[8192 + ((b[3] << 4) | (b[4] >> 4))]};
            const double t = (double)(page[r] + period[r] * i) / 1e9;
            const double tv = interp_forward(t, xp, fp, lenxp, &j, &slope);
            acc_add(&blk, v, t);
            if (isfinite(tv)) {
                blk.ts += tv;
                blk.tc++;
            }
            blk.tl = t;
            if (blk.n == size)
                acc_emit(&blk, out, row++, t0o, tlo, tmo);
        }
    }
    if (flush && blk.n)
        acc_emit(&blk, out, row++, t0o, tlo, tmo);
    acc_store(&blk, S);
    Py_END_ALLOW_THREADS

    result = PyLong_FromSsize_t(row);
done:
    PyMem_RawFree(table);
    PyBuffer_Release(&data_v);
    PyBuffer_Release(&counts_v);
    PyBuffer_Release(&page_v);
    PyBuffer_Release(&period_v);
    PyBuffer_Release(&gain_v);
    PyBuffer_Release(&off_v);
    PyBuffer_Release(&xp_v);
    PyBuffer_Release(&fp_v);
    PyBuffer_Release(&carry_v);
    for (int i = 0; i < 7; i++)
        PyBuffer_Release(&o[i]);
    return result;
}

static PyMethodDef methods[] = {
    {"window_std", window_std, METH_VARARGS,
     "window_std(n, mean, m2, nb, w, out): per-axis std of every w consecutive blocks."},
    {"block_stats", block_stats, METH_VARARGS,
     "block_stats(acc, m, size, mean, m2, lo, hi): per-block mean, squared deviations, "
     "min and max of m rows of 3 float64, float32, int16 or int32 samples (any strides), "
     "summed in float64 into the (nb, 3) outputs."},
    {"block_keep", block_keep, METH_VARARGS,
     "block_keep(mean, m2, lo, hi, nb, bound, rail_level, rail_count, rail_m2, t_mean, "
     "t_m2, t_lo, t_hi, t_flat, rows) -> (kept, first_bad): flat, motion and rail tests "
     "of a chunk's blocks, the kept ones written to the table."},
    {"run_sums", run_sums, METH_VARARGS,
     "run_sums(n, mean, m2, temp, lo, hi, k, cn, c1, c2, ct, ctn) -> has_temperature: "
     "cumulative sums over block ranges, each about its first block's mean."},
    {"range_median", range_median, METH_VARARGS,
     "range_median(m2, n, lo, hi, k, out): per-axis median of m2 / max(n - 1, 1) over each "
     "of k block ranges [lo, hi)."},
    {"cwa_check", cwa_check, METH_VARARGS,
     "cwa_check(raw, k, ok, sec) -> valid: the valid .cwa blocks of raw and their times."},
    {"cwa_times", cwa_times, METH_VARARGS,
     "cwa_times(raw, idx, sec, nps, fractional, max_samples, last, first_ns, count, anchor, "
     "temp) -> (forward, last): the times, counts and temperatures of valid .cwa blocks."},
    {"cwa_decode", cwa_decode, METH_VARARGS,
     "cwa_decode(raw, idx, first_ns, count, pos, anchor, temp, packed, axes, nps, scale, "
     "unit, gyro_scale, acc, time, temperature, gyro): the samples of .cwa blocks."},
    {"cwa_stats", cwa_stats, METH_VARARGS,
     "cwa_stats(raw, idx, first_ns, count, begin, anchor, temp, packed, axes, nps, scale, "
     "size, g_a, g_z, tail, flush, carry_in, carry_out, mean, m2, lo, hi, t0, tl, tmean) "
     "-> rows: the detector's block sums of .cwa blocks, with no array of samples."},
    {"bin_pages", bin_pages, METH_VARARGS,
     "bin_pages(text, page_ns, temp, freq, data) -> k: the GENEActiv pages of text in the "
     "usual layout (-1: not that layout)."},
    {"bin_samples", bin_samples, METH_VARARGS,
     "bin_samples(data, n, gain, offset, out): GENEActiv samples in g, float32."},
    {"gt3x_starts", gt3x_starts, METH_VARARGS,
     "gt3x_starts(buf, out) -> m: the offsets of the whole log.bin records of buf, then of "
     "the first one cut."},
    {"gt3x_activity", gt3x_activity, METH_VARARGS,
     "gt3x_activity(data, pos, n, scale, out): the 12-bit samples of ACTIVITY records in g, "
     "float32."},
    {"gt3x_stats", gt3x_stats, METH_VARARGS,
     "gt3x_stats(data, pos, n, scale, start_ns, step, size, flush, carry, mean, m2, lo, hi, "
     "t0, tl): the detector's block sums of ACTIVITY records, carried from call to call."},
    {"bin_stats", bin_stats, METH_VARARGS,
     "bin_stats(data, counts, page_ns, period_ns, gain, offset, xp, fp, size, flush, carry, "
     "mean, m2, lo, hi, t0, tl, tmean): the detector's block sums of GENEActiv pages, "
     "carried from call to call."},
    {"block_mean", block_mean, METH_VARARGS,
     "block_mean(x, m, size, out): per-block mean of the finite values of x."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernels", "Compiled per-block reductions of the still detector.",
    -1, methods,
};

PyMODINIT_FUNC
PyInit__kernels(void)
{
    fill_hex_table();
    return PyModule_Create(&module);
}
