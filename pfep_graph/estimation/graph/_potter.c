/* The per-epoch loop of the filtered history's Potter update, compiled.
 *
 * The same update as the Python loop of filtered_potter._potter_segment, call
 * for call: for each epoch's whitened rows J (m x n, on the active columns),
 *
 *     V = U^T J^T,  L L^T = V^T V + I (dsyrk, lower),  X^T = V (L + I)^-T L^-1,
 *     U^T <- U^T - X^T (U V)^T            (so that U U^T = P - P J^T S^-1 J P),
 *
 * with U kept as U^T in Fortran order. Measured in Python, each of the nine
 * BLAS/LAPACK calls an epoch costs about as much in call overhead (f2py
 * argument parsing, array creation) as in arithmetic on these 15..50-row
 * matrices; here the loop calls the same routines directly.
 *
 * BLAS and LAPACK are scipy's own (the function pointers that
 * scipy.linalg.cython_blas and cython_lapack export as capsules: dgemm, dsyrk,
 * dtrsm, dpotrf): the same
 * library, and the same thread limits (threadpoolctl), as the Python path.
 * No numpy headers: arrays arrive through the buffer protocol.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdlib.h>
#include <string.h>

typedef void (*gemm_t)(char *, char *, int *, int *, int *, double *, double *, int *, double *,
                       int *, double *, double *, int *);
typedef void (*trsm_t)(char *, char *, char *, char *, int *, int *, double *, double *, int *,
                       double *, int *);
typedef void (*potrf_t)(char *, int *, double *, int *, int *);
typedef void (*syrk_t)(char *, char *, int *, int *, double *, double *, int *, double *, double *, int *);

static gemm_t dgemm_p = NULL;
static trsm_t dtrsm_p = NULL;
static potrf_t dpotrf_p = NULL;
static syrk_t dsyrk_p = NULL;

static void *capsule_pointer(const char *module, const char *name)
{
    PyObject *mod = PyImport_ImportModule(module);
    if (!mod)
        return NULL;
    PyObject *capi = PyObject_GetAttrString(mod, "__pyx_capi__");
    Py_DECREF(mod);
    if (!capi)
        return NULL;
    PyObject *cap = PyDict_GetItemString(capi, name);      /* borrowed */
    void *p = NULL;
    if (!cap)
        PyErr_Format(PyExc_ImportError, "%s.__pyx_capi__ has no %s", module, name);
    else
        p = PyCapsule_GetPointer(cap, PyCapsule_GetName(cap));
    Py_DECREF(capi);
    return p;
}

/* a float64 buffer of ``len`` items, contiguous in the given order ('C' or 'F') */
static int get_f64(PyObject *obj, Py_buffer *view, int flags, Py_ssize_t len, const char *what)
{
    if (PyObject_GetBuffer(obj, view, flags | PyBUF_FORMAT) < 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_ValueError, "potter_epochs: %s must be a writable float64 array of %zd items "
                     "in %s order", what, len, (flags & PyBUF_F_CONTIGUOUS) == PyBUF_F_CONTIGUOUS ?
                     "Fortran" : "C");
        return -1;
    }
    if (view->itemsize != 8 || !view->format || strcmp(view->format, "d") != 0 || view->len != 8 * len) {
        PyErr_Format(PyExc_ValueError, "potter_epochs: %s must be float64 of %zd items", what, len);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* potter_epochs(ut, obs_h, slots, vals, trans, c0, bpos, nl, k0, bounds, w, px, va, vp, n, n_ep)
 * -> -1, or the index of the epoch whose innovation covariance is not positive definite.
 *
 * Epoch k's rows on the n active columns of z are formed here, as
 * chain.condensed_rows forms them: the bias part of row r from its slots (the value
 * vals[r, s] added on active column bpos[slots[r, s]], slot by slot: ChainSystem.obs_g's
 * order), plus, on the last ng = n - nl columns (z_G, the columns L_k touches), h_r L_k
 * with h_r = obs_h[r] and L_k = trans[k, :, c0:c0 + ng].
 * After each epoch's update the read-out of U (U U^T = P over the active columns):
 * P_x = (L_k U_G)(L_k U_G)^T (dsyrk, mirrored: exactly symmetric), the active variances
 * diag(U U^T) and the parked blocks' diag((W U_G)(W U_G)^T), every one a sum of squares.
 *
 * ut: (n, n) float64, Fortran order: U^T, updated in place (U after the last epoch).
 * obs_h: (M, 6) float64, slots: (M, s) int64 (B-space column, -1: none), vals: (M, s)
 *        float64, C order: the whitened observation rows.
 * trans: (K, 6, W) float64, C order: the condensed transition M_k.
 * bpos: (n_b,) int64: the active column of each B-space column (-1: not active);
 * nl: local columns first; k0: the epoch of the first epoch here.
 * bounds: (E + 1,) int64: epoch k0 + e's rows are obs rows bounds[e]:bounds[e + 1].
 * w: (np, ng) float64, C order: the parked blocks' W (np may be 0).
 * px: (E, 6, 6), va: (E, n), vp: (E, np) float64, C order: written.
 */
static int get_i64(PyObject *obj, Py_buffer *view, Py_ssize_t len, const char *what)
{
    int got = PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) == 0;
    if (!got)
        PyErr_Clear();
    if (!got || view->itemsize != 8 || view->len != 8 * len || !view->format
        || (strcmp(view->format, "l") && strcmp(view->format, "q"))) {
        if (got)
            PyBuffer_Release(view);
        if (!PyErr_Occurred())
            PyErr_Format(PyExc_ValueError, "potter_epochs: %s must be int64 of %zd items", what, len);
        return -1;
    }
    return 0;
}

#define N_BUF 11

static void release(Py_buffer *views, int n_views)
{
    for (int i = 0; i < n_views; i++)
        PyBuffer_Release(&views[i]);
}

static PyObject *potter_epochs(PyObject *self, PyObject *args)
{
    PyObject *o_ut, *o_h, *o_sl, *o_g, *o_m, *o_gc, *o_b, *o_w, *o_px, *o_va, *o_vp;
    Py_ssize_t c0, nl, k0, n, n_ep;
    if (!PyArg_ParseTuple(args, "OOOOOnOnnOOOOOnn", &o_ut, &o_h, &o_sl, &o_g, &o_m, &c0, &o_gc, &nl, &k0,
                          &o_b, &o_w, &o_px, &o_va, &o_vp, &n, &n_ep))
        return NULL;
    if (n <= 0 || n_ep < 0 || n > 100000 || nl < 0 || nl > n || k0 < 0 || c0 < 0) {
        PyErr_SetString(PyExc_ValueError, "potter_epochs: bad sizes");
        return NULL;
    }
    Py_buffer bufs[N_BUF];
    int got = 0;
    if (get_f64(o_ut, &bufs[0], PyBUF_F_CONTIGUOUS | PyBUF_WRITABLE, n * n, "ut") < 0)
        goto fail;
    got = 1;
    PyObject *o2[4] = {o_h, o_g, o_m, o_w};
    const char *names[4] = {"obs_h", "vals", "trans", "w"};
    for (int i = 0; i < 4; i++) {
        if (PyObject_GetBuffer(o2[i], &bufs[1 + i], PyBUF_C_CONTIGUOUS | PyBUF_ND | PyBUF_FORMAT) < 0) {
            PyErr_Clear();
            PyErr_Format(PyExc_ValueError, "potter_epochs: %s must be float64, C order", names[i]);
            goto fail;
        }
        got++;
        if (bufs[1 + i].itemsize != 8 || strcmp(bufs[1 + i].format, "d")
            || bufs[1 + i].ndim != (i == 2 ? 3 : 2)) {
            PyErr_Format(PyExc_ValueError, "potter_epochs: %s must be float64, C order", names[i]);
            goto fail;
        }
    }
    if (PyObject_GetBuffer(o_gc, &bufs[5], PyBUF_C_CONTIGUOUS | PyBUF_ND | PyBUF_FORMAT) < 0) {
        PyErr_Clear();
        PyErr_SetString(PyExc_ValueError, "potter_epochs: bpos must be int64, C order");
        goto fail;
    }
    got++;
    if (bufs[5].itemsize != 8 || bufs[5].ndim != 1 || (strcmp(bufs[5].format, "l") && strcmp(bufs[5].format, "q"))) {
        PyErr_SetString(PyExc_ValueError, "potter_epochs: bpos must be int64, C order");
        goto fail;
    }
    if (get_i64(o_b, &bufs[6], n_ep + 1, "bounds") < 0)
        goto fail;
    got++;
    const Py_ssize_t n_rows = bufs[1].shape[0], k_ep = bufs[3].shape[0],
                     width = bufs[3].shape[2], n_p = bufs[4].shape[0];
    int ng = (int)(n - nl), np_ = (int)n_p;
    if (get_f64(o_px, &bufs[7], PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE, n_ep * 36, "px") < 0)
        goto fail;
    got++;
    if (get_f64(o_va, &bufs[8], PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE, n_ep * n, "va") < 0)
        goto fail;
    got++;
    if (get_f64(o_vp, &bufs[9], PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE, n_ep * n_p, "vp") < 0)
        goto fail;
    got++;
    const Py_ssize_t n_slot = bufs[2].shape[1], n_bb = bufs[5].shape[0];
    if (get_i64(o_sl, &bufs[10], n_rows * n_slot, "slots") < 0)
        goto fail;
    got++;
    if (bufs[1].shape[1] != 6 || bufs[2].shape[0] != n_rows || bufs[3].shape[1] != 6 || c0 + ng > width
        || k0 + n_ep > k_ep || (n_p > 0 && bufs[4].shape[1] != ng)) {
        PyErr_SetString(PyExc_ValueError, "potter_epochs: inconsistent obs_h, vals, trans, w shapes");
        goto fail;
    }
    const double *hb = (const double *)bufs[1].buf, *gb = (const double *)bufs[2].buf,
                 *mb = (const double *)bufs[3].buf, *wb = (const double *)bufs[4].buf;
    const long long *bpos = (const long long *)bufs[5].buf, *bd = (const long long *)bufs[6].buf,
                    *slots = (const long long *)bufs[10].buf;
    double *ut = (double *)bufs[0].buf, *px = (double *)bufs[7].buf, *va = (double *)bufs[8].buf,
           *vp = (double *)bufs[9].buf;
    long long m_max = 0;
    int bad = 0;
    for (Py_ssize_t c = 0; c < n_bb; c++)
        if (bpos[c] >= n)
            bad = 1;
    if (n_ep > 0 && bd[0] >= 0 && bd[n_ep] <= n_rows)
        for (long long i = bd[0] * n_slot; i < bd[n_ep] * n_slot; i++)
            if (slots[i] >= n_bb)
                bad = 1;
    for (Py_ssize_t e = 0; e < n_ep; e++) {
        long long m = bd[e + 1] - bd[e];
        if (m < 0 || m > 100000 || bd[e] < 0 || bd[e + 1] > n_rows)
            bad = 1;
        if (m > m_max)
            m_max = m;
    }
    if (bad) {
        PyErr_SetString(PyExc_ValueError, "potter_epochs: bounds, slots or bpos outside the rows");
        goto fail;
    }
    size_t nwork = (size_t)(3 * n * m_max + 2 * m_max * m_max + 6 * n + n * (n_p > 0 ? n_p : 1));
    double *work = (double *)malloc(sizeof(double) * nwork);
    if (!work) {
        PyErr_NoMemory();
        goto fail;
    }
    long failed = -1;
    Py_BEGIN_ALLOW_THREADS
    double *v = work, *uv = work + n * m_max, *s = work + 2 * n * m_max, *li = s + m_max * m_max;
    double *jt = li + m_max * m_max, *yt = jt + n * m_max, *st = yt + 6 * n;
    int in = (int)n, six = 6, ldm = (int)width, ldg = ng > 0 ? ng : 1;
    double one = 1.0, zero = 0.0, mone = -1.0;
    char cN = 'N', cT = 'T', cL = 'L', cR = 'R', cU = 'U';
    for (Py_ssize_t e = 0; e < n_ep; e++) {
        int m = (int)(bd[e + 1] - bd[e]);
        const double *lke = mb + (k0 + e) * 6 * width + c0;       /* L_k^T (ng, 6), ld W */
        if (m > 0) {
            /* J^T (n, m), Fortran order: the bias part from the slots, then h_r L_k on z_G */
            memset(jt, 0, sizeof(double) * (size_t)(n * m));
            for (int r = 0; r < m; r++) {
                const double *grow = gb + (bd[e] + r) * n_slot;
                const long long *srow = slots + (bd[e] + r) * n_slot;
                double *dst = jt + (Py_ssize_t)r * n;
                for (Py_ssize_t q = 0; q < n_slot; q++)
                    if (srow[q] >= 0 && bpos[srow[q]] >= 0)
                        dst[bpos[srow[q]]] += grow[q];
            }
            if (ng > 0)
                dgemm_p(&cN, &cN, &ng, &m, &six, &one, (double *)lke, &ldm,
                        (double *)(hb + bd[e] * 6), &six, &one, jt + nl, &in);
            /* V = U^T J^T */
            dgemm_p(&cN, &cN, &in, &m, &in, &one, ut, &in, jt, &in, &zero, v, &in);
            /* S = V^T V + I (lower triangle); L = chol(S) */
            for (int c = 0; c < m; c++)
                for (int r = 0; r < m; r++)
                    s[r + c * m] = (r == c) ? 1.0 : 0.0;
            dsyrk_p(&cL, &cT, &m, &in, &one, v, &in, &one, s, &m);
            int info = 0;
            dpotrf_p(&cL, &m, s, &m, &info);
            for (int c = 0; c < m && info == 0; c++)      /* NaN passes dpotrf's test (NaN <= 0 is false) */
                if (!(s[c + c * m] > 0.0 && s[c + c * m] < 1e308))
                    info = c + 1;
            if (info != 0) {
                failed = (long)e;
                break;
            }
            for (int c = 0; c < m; c++)            /* L clean; L + I */
                for (int r = 0; r < m; r++) {
                    if (r < c)
                        s[r + c * m] = 0.0;
                    li[r + c * m] = s[r + c * m] + (r == c ? 1.0 : 0.0);
                }
            /* U V */
            dgemm_p(&cT, &cN, &in, &m, &in, &one, ut, &in, v, &in, &zero, uv, &in);
            /* X^T = V (L + I)^-T L^-1, in place of V */
            dtrsm_p(&cR, &cL, &cT, &cN, &in, &m, &one, li, &m, v, &in);
            dtrsm_p(&cR, &cL, &cN, &cN, &in, &m, &one, s, &m, v, &in);
            /* U^T -= X^T (U V)^T */
            dgemm_p(&cN, &cT, &in, &in, &m, &mone, v, &in, uv, &in, &one, ut, &in);
        }
        /* read-out: U_G^T = ut[:, nl:] (n, ng), ld n */
        double *pe = px + e * 36;
        if (ng > 0) {
            dgemm_p(&cN, &cN, &in, &six, &ng, &one, ut + nl * n, &in, (double *)lke, &ldm, &zero, yt, &in);
            dsyrk_p(&cU, &cT, &six, &in, &one, yt, &in, &zero, pe, &six);
            for (int c = 0; c < 6; c++)
                for (int r = c + 1; r < 6; r++)
                    pe[r + c * 6] = pe[c + r * 6];
        } else {
            for (int i = 0; i < 36; i++)
                pe[i] = 0.0;
        }
        for (Py_ssize_t c = 0; c < n; c++) {
            const double *col = ut + c * n;
            double acc = 0.0;
            for (Py_ssize_t j = 0; j < n; j++)
                acc += col[j] * col[j];
            va[e * n + c] = acc;
        }
        if (np_ > 0) {
            dgemm_p(&cN, &cN, &in, &np_, &ng, &one, ut + nl * n, &in, (double *)wb, &ldg, &zero, st, &in);
            for (int p = 0; p < np_; p++) {
                const double *col = st + (Py_ssize_t)p * n;
                double acc = 0.0;
                for (Py_ssize_t j = 0; j < n; j++)
                    acc += col[j] * col[j];
                vp[e * n_p + p] = acc;
            }
        }
    }
    Py_END_ALLOW_THREADS
    free(work);
    release(bufs, got);
    return PyLong_FromLong(failed);
fail:
    release(bufs, got);
    return NULL;
}

static PyMethodDef methods[] = {
    {"potter_epochs", potter_epochs, METH_VARARGS,
     "potter_epochs(ut, obs_h, slots, vals, trans, c0, bpos, nl, k0, bounds, w, px, va, vp, n, n_ep) -> "
     "-1 or the failing epoch: Potter's update of U^T (Fortran order, in place) by each epoch's "
     "rows, and the read-out after each epoch into px, va, vp."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_potter",
                                    "The filtered history's per-epoch Potter update, compiled.", -1,
                                    methods};

PyMODINIT_FUNC PyInit__potter(void)
{
    dgemm_p = (gemm_t)capsule_pointer("scipy.linalg.cython_blas", "dgemm");
    if (!dgemm_p)
        return NULL;
    dtrsm_p = (trsm_t)capsule_pointer("scipy.linalg.cython_blas", "dtrsm");
    if (!dtrsm_p)
        return NULL;
    dpotrf_p = (potrf_t)capsule_pointer("scipy.linalg.cython_lapack", "dpotrf");
    if (!dpotrf_p)
        return NULL;
    dsyrk_p = (syrk_t)capsule_pointer("scipy.linalg.cython_blas", "dsyrk");
    if (!dsyrk_p)
        return NULL;
    return PyModule_Create(&module);
}
