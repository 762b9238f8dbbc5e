/* Compiled servo cycle of CartesianStiffnessServo (seed 001): one call per 1 kHz cycle.
 *
 * What the Python fast path (servo.py `_servo_fast`, `_limit_fast`) does in ~40 numpy / Python
 * calls, done here in one: tool pose and Jacobian from Pinocchio's data (data.J, data.oMi, read
 * through live numpy views), pose error (Pinocchio's log3 algorithm), error clamp, elbow angle and
 * its Jacobian row, the six laws (2) (6) (7) (8) (9) (11), gravity and friction compensation,
 * torque-rate and torque limits. For the laws with M Pinocchio's computeAllTerms is called from
 * Python before and this file reads its results; for the others on a revolute-z chain it computes
 * the joint placements and Jacobians itself (own_fk, as computeJointJacobians), and g(q) always
 * (own_gravity, as computeGeneralizedGravity): no boost.python call for those cycles.
 *
 * No ROS, no numpy C API: buffers through the Python buffer protocol, float64, any strides.
 * Anything unusual (non-finite or non-physical input, a rotation error near pi, an unhealthy
 * elbow parameterisation, a matrix that is not positive definite, a non-finite torque) returns an
 * int code before any state is changed, and the caller runs the Python path for that cycle, which
 * gives the reason text. Python wrapper: servo/kernel.py. Units SI.
 *
 * Build: setup.py (optional extension: without a C compiler the pure-Python path is used).
 * Compile without -ffast-math: the NaN tests and the limit semantics need IEEE comparisons.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define NMAX 7
#define SNAP 1e-12             /* command_filter.SNAP */
#define SNAP_STIFFNESS 1e-9    /* command_filter.SNAP_STIFFNESS */
#define NS_MIN_PIVOT_RATIO 1e-10   /* null_space.MIN_PIVOT_RATIO */
#define NFEATURES 23           /* items of cycle()'s features tuple */

enum { OK = 0, BAD_INPUT = 1, SINGULAR_LOG = 2, ELBOW_UNHEALTHY = 3, NOT_POSDEF = 4, NOT_FINITE = 5 };

/* ------------------------------------------------------------------ buffers */
typedef struct {
    PyObject *obj;
    Py_buffer view;
    int held;
} Arg;

static void arg_release(Arg *a)
{
    if (a->held) {
        PyBuffer_Release(&a->view);
        Py_DECREF(a->obj);
        a->held = 0;
        a->obj = NULL;
    }
}

/* Acquire (or reuse, if the same object as last time) a float64 buffer of shape (d0) or (d0, d1). */
static int arg_get(Arg *a, PyObject *obj, int writable, const char *name, int ndim, Py_ssize_t d0, Py_ssize_t d1)
{
    if (a->held && a->obj == obj)
        return 0;
    arg_release(a);
    if (PyObject_GetBuffer(obj, &a->view, PyBUF_STRIDES | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    const char *f = a->view.format ? a->view.format : "B";
    if (*f == '<' || *f == '=' || *f == '@')
        f++;
    if (strcmp(f, "d") != 0 || a->view.itemsize != 8 || a->view.ndim != ndim || a->view.shape[0] != d0
        || (ndim == 2 && a->view.shape[1] != d1)) {
        PyBuffer_Release(&a->view);
        PyErr_Format(PyExc_ValueError, "%s: expected a float64 array of shape (%zd%s%zd)", name, d0,
                     ndim == 2 ? ", " : "", ndim == 2 ? d1 : (Py_ssize_t)0);
        return -1;
    }
    Py_INCREF(obj);
    a->obj = obj;
    a->held = 1;
    return 0;
}

static inline double at1(const Arg *a, Py_ssize_t i)
{
    return *(const double *)((const char *)a->view.buf + i * a->view.strides[0]);
}

static inline double at2(const Arg *a, Py_ssize_t i, Py_ssize_t j)
{
    return *(const double *)((const char *)a->view.buf + i * a->view.strides[0] + j * a->view.strides[1]);
}

static inline double *ptr1(Arg *a, Py_ssize_t i)
{
    return (double *)((char *)a->view.buf + i * a->view.strides[0]);
}

static inline double *ptr2(Arg *a, Py_ssize_t i, Py_ssize_t j)
{
    return (double *)((char *)a->view.buf + i * a->view.strides[0] + j * a->view.strides[1]);
}

static void load2(const Arg *a, double *dst, int rows, int cols)
{
    for (int i = 0; i < rows; i++)
        for (int j = 0; j < cols; j++)
            dst[i * cols + j] = at2(a, i, j);
}

/* ------------------------------------------------------------------ small dense algebra */
static void cross(const double *a, const double *b, double *out)
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* dst = diag(M, M) src for a 6 x n Jacobian (row-major, linear rows on top): both 3-row blocks
 * turned by the 3 x 3 M, whose element (i, k) is M[i * rs + k * cs] (rs, cs: its row and column
 * strides, so a rotation's transpose or the rotation block of a 4 x 4 pose serve as they lie). */
static void rotate_jacobian(const double *M, int rs, int cs, const double *src, double *dst, int n)
{
    for (int c = 0; c < n; c++)
        for (int i = 0; i < 3; i++) {
            double sl = 0.0, sa = 0.0;
            for (int k = 0; k < 3; k++) {
                sl += M[i * rs + k * cs] * src[k * n + c];
                sa += M[i * rs + k * cs] * src[(3 + k) * n + c];
            }
            dst[i * n + c] = sl;
            dst[(3 + i) * n + c] = sa;
        }
}

/* y = A^T x for a row-major rows x cols A (x: rows, y: cols). */
static void mat_t_vec(const double *A, const double *x, double *y, int rows, int cols)
{
    for (int c = 0; c < cols; c++) {
        double s = 0.0;
        for (int k = 0; k < rows; k++)
            s += A[k * cols + c] * x[k];
        y[c] = s;
    }
}

/* f = w - K (J v): a Cartesian wrench minus 6x6 damping of the tool velocity J v (J: 6 x n). */
static void damped_wrench(const double *J, const double *v, const double *K, const double *w, double *f, int n)
{
    double Jq[6];
    for (int k = 0; k < 6; k++) {
        double s = 0.0;
        for (int c = 0; c < n; c++)
            s += J[k * n + c] * v[c];
        Jq[k] = s;
    }
    for (int k = 0; k < 6; k++) {
        double s = 0.0;
        for (int j = 0; j < 6; j++)
            s += K[k * 6 + j] * Jq[j];
        f[k] = w[k] - s;
    }
}

/* Cholesky M = L L^T of an n x n symmetric matrix (row-major, lower triangle used); 0 on success. */
static int cholesky(const double *M, double *L, int n)
{
    memset(L, 0, sizeof(double) * n * n);
    for (int j = 0; j < n; j++) {
        double d = M[j * n + j];
        for (int k = 0; k < j; k++)
            d -= L[j * n + k] * L[j * n + k];
        if (!(d > 0.0))
            return -1;
        d = sqrt(d);
        L[j * n + j] = d;
        for (int i = j + 1; i < n; i++) {
            double s = M[i * n + j];
            for (int k = 0; k < j; k++)
                s -= L[i * n + k] * L[j * n + k];
            L[i * n + j] = s / d;
        }
    }
    return 0;
}

/* x = (L L^T)^-1 b in place (b length n). */
static void chol_solve(const double *L, double *b, int n)
{
    for (int i = 0; i < n; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++)
            s -= L[i * n + k] * b[k];
        b[i] = s / L[i * n + i];
    }
    for (int i = n - 1; i >= 0; i--) {
        double s = b[i];
        for (int k = i + 1; k < n; k++)
            s -= L[k * n + i] * b[k];
        b[i] = s / L[i * n + i];
    }
}

/* Eigen-decomposition of a symmetric n x n matrix (cyclic Jacobi): A = W diag(lam) W^T. */
static void jacobi_eigen(const double *A_in, double *lam, double *W, int n)
{
    double A[NMAX * NMAX];
    memcpy(A, A_in, sizeof(double) * n * n);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            W[i * n + j] = i == j ? 1.0 : 0.0;
    for (int sweep = 0; sweep < 100; sweep++) {
        double off = 0.0, diag = 0.0;
        for (int i = 0; i < n; i++) {
            diag += A[i * n + i] * A[i * n + i];
            for (int j = i + 1; j < n; j++)
                off += A[i * n + j] * A[i * n + j];
        }
        if (off <= 1e-34 * diag || off == 0.0)
            break;
        for (int p = 0; p < n - 1; p++) {
            for (int q = p + 1; q < n; q++) {
                double apq = A[p * n + q];
                if (apq == 0.0)
                    continue;
                double theta = (A[q * n + q] - A[p * n + p]) / (2.0 * apq);
                double t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
                for (int k = 0; k < n; k++) {          /* A <- A G (columns p, q) */
                    double akp = A[k * n + p], akq = A[k * n + q];
                    A[k * n + p] = c * akp - s * akq;
                    A[k * n + q] = s * akp + c * akq;
                }
                for (int k = 0; k < n; k++) {          /* A <- G^T A (rows p, q) */
                    double apk = A[p * n + k], aqk = A[q * n + k];
                    A[p * n + k] = c * apk - s * aqk;
                    A[q * n + k] = s * apk + c * aqk;
                }
                for (int k = 0; k < n; k++) {          /* W <- W G */
                    double wkp = W[k * n + p], wkq = W[k * n + q];
                    W[k * n + p] = c * wkp - s * wkq;
                    W[k * n + q] = s * wkp + c * wkq;
                }
            }
        }
    }
    for (int i = 0; i < n; i++)
        lam[i] = A[i * n + i];
}

/* Dynamic damping B (seed 001, eq. 12) for inertia M and stiffness K (n x n): damping.py's
 * dynamic_damping through L^-1 K L^-T = W diag(lam) W^T, B = (L W) diag(2 zeta sqrt(max(lam, m))) (L W)^T. */
static int dynamic_damping(const double *M, const double *K, double zeta, double min_eig, double *B, int n)
{
    double L[NMAX * NMAX], X[NMAX * NMAX], A[NMAX * NMAX], W[NMAX * NMAX], lam[NMAX], LW[NMAX * NMAX];
    if (cholesky(M, L, n))
        return -1;
    /* X = L^-1 K (forward substitution per column), A = X L^-T = (L^-1 X^T)^T, symmetric */
    for (int c = 0; c < n; c++)
        for (int i = 0; i < n; i++) {
            double s = K[i * n + c];
            for (int k = 0; k < i; k++)
                s -= L[i * n + k] * X[k * n + c];
            X[i * n + c] = s / L[i * n + i];
        }
    for (int r = 0; r < n; r++)              /* row r of A = L^-1 applied to row r of X */
        for (int i = 0; i < n; i++) {
            double s = X[r * n + i];
            for (int k = 0; k < i; k++)
                s -= L[i * n + k] * A[r * n + k];
            A[r * n + i] = s / L[i * n + i];
        }
    for (int i = 0; i < n; i++)
        for (int j = i + 1; j < n; j++) {
            double m = 0.5 * (A[i * n + j] + A[j * n + i]);
            A[i * n + j] = A[j * n + i] = m;
        }
    jacobi_eigen(A, lam, W, n);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int k = 0; k <= i; k++)
                s += L[i * n + k] * W[k * n + j];
            LW[i * n + j] = s;
        }
    double f[NMAX];
    for (int k = 0; k < n; k++)
        f[k] = 2.0 * zeta * sqrt(lam[k] > min_eig ? lam[k] : min_eig);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int k = 0; k < n; k++)
                s += LW[i * n + k] * f[k] * LW[j * n + k];
            B[i * n + j] = s;
        }
    return 0;
}

/* Pinocchio's log3 (src/spatial/log.hxx) for the non-singular branch; -1 near theta = pi. */
static int log3(const double *R, double *w)
{
    const double eps = 2.220446049250313e-16;
    const double prec = cbrt(eps);         /* TaylorSeriesExpansion<double>::precision<2>() = eps^(1/3) */
    double c0[3] = {R[0], R[3], R[6]}, c1[3] = {R[1], R[4], R[7]}, c2[3];
    double n0 = sqrt(c0[0] * c0[0] + c0[1] * c0[1] + c0[2] * c0[2]);
    double n1 = sqrt(c1[0] * c1[0] + c1[1] * c1[1] + c1[2] * c1[2]);
    for (int k = 0; k < 3; k++) {
        c0[k] /= n0;
        c1[k] /= n1;
    }
    cross(c0, c1, c2);
    cross(c1, c2, c0);
    double Rn[9] = {c0[0], c1[0], c2[0], c0[1], c1[1], c2[1], c0[2], c1[2], c2[2]};
    double tr = Rn[0] + Rn[4] + Rn[8];
    double cos_value = (tr - 1.0) / 2.0;
    if (!(cos_value >= -1.0 + prec))
        return -1;                          /* singular branch (theta near pi): Python path */
    double acos_expansion = sqrt(2.0 * (1.0 - cos_value) + eps * eps);
    double theta = tr <= 3.0 - prec ? acos(cos_value) : acos_expansion;
    double a[3] = {0.5 * (Rn[7] - Rn[5]), 0.5 * (Rn[2] - Rn[6]), 0.5 * (Rn[3] - Rn[1])};
    double nsq = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
    double t = theta >= prec ? theta / sin(theta) : 1.0 + nsq / 6.0 + nsq * nsq * 3.0 / 40.0;
    for (int k = 0; k < 3; k++)
        w[k] = t * a[k];
    return 0;
}

/* Pinocchio's exp3 (src/spatial/explog.hxx): R = exp([v]x). */
static void exp3(const double *v, double *R)
{
    const double eps = 2.220446049250313e-16;
    const double prec = sqrt(sqrt(eps));      /* TaylorSeriesExpansion<double>::precision<3>() = eps^(1/4) */
    double t2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + eps * eps;
    double t = sqrt(t2), st = sin(t), ct = cos(t);
    double a2 = t > prec ? (1.0 - ct) / t2 : 0.5 - t2 / 24.0;
    double a1 = t > prec ? st / t : 1.0 - t2 / 6.0;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            R[i * 3 + j] = a2 * v[i] * v[j];
    R[1] -= a1 * v[2];
    R[3] += a1 * v[2];
    R[2] += a1 * v[1];
    R[6] -= a1 * v[1];
    R[5] -= a1 * v[0];
    R[7] += a1 * v[0];
    ct = t > prec ? ct : 1.0 - t2 / 2.0;
    R[0] += ct;
    R[4] += ct;
    R[8] += ct;
}

/* Step fraction of a first-order lag (command_filter._gain): tau 0 -> 1. */
static double lag_gain(double dt, double tau)
{
    return tau == 0.0 ? 1.0 : -expm1(-dt / tau);
}

/* Path parameter one cycle further (command_filter.CommandFilter._advance). */
static double advance(double s, double dt, double tau, double rate, double length)
{
    double step = lag_gain(dt, tau) * (1.0 - s);
    if (length > 0.0 && step * length > rate * dt)
        step = rate * dt / length;
    s += step;
    return ((1.0 - s) * length <= SNAP || s >= 1.0) ? 1.0 : s;
}

/* Null-space torque tau_0 - J^T (J M^-1 J^T)^-1 J M^-1 tau_0 (null_space.torque_fast), added to out;
 * -1 (nothing added) when M or J M^-1 J^T is not positive definite or J M^-1 J^T's squared Cholesky
 * pivots span more than 1 / NS_MIN_PIVOT_RATIO (near a singularity: the term is dropped). */
static int null_space_torque(const double *M, const double *J, const double *t0, double *out, int n)
{
    double L[NMAX * NMAX], X[NMAX * 7], Y[6 * 7], L6[36], z[6];
    if (cholesky(M, L, n))
        return -1;
    for (int k = 0; k < 7; k++) {          /* columns of X = M^-1 [J^T, tau_0] */
        double col[NMAX];
        for (int c = 0; c < n; c++)
            col[c] = k < 6 ? J[k * n + c] : t0[c];
        chol_solve(L, col, n);
        for (int c = 0; c < n; c++)
            X[c * 7 + k] = col[c];
    }
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 7; j++) {
            double s = 0.0;
            for (int c = 0; c < n; c++)
                s += J[i * n + c] * X[c * 7 + j];
            Y[i * 7 + j] = s;
        }
    double A6[36];
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 6; j++)
            A6[i * 6 + j] = Y[(i > j ? i : j) * 7 + (i > j ? j : i)];   /* lower triangle, as LAPACK reads it */
    if (cholesky(A6, L6, 6))
        return -1;
    double dmin = INFINITY, dmax = 0.0;
    for (int i = 0; i < 6; i++) {
        double d = L6[i * 6 + i] * L6[i * 6 + i];
        dmin = d < dmin ? d : dmin;
        dmax = d > dmax ? d : dmax;
    }
    if (!(dmin >= NS_MIN_PIVOT_RATIO * dmax))
        return -1;
    for (int i = 0; i < 6; i++)
        z[i] = Y[i * 7 + 6];
    chol_solve(L6, z, 6);
    for (int c = 0; c < n; c++) {
        double s = 0.0;
        for (int k = 0; k < 6; k++)
            s += J[k * n + c] * z[k];
        out[c] += t0[c] - s;
    }
    return 0;
}

/* Kop = V diag(2 zeta sqrt(max(w, 0))) V^T for K = V diag(w) V^T (servo._apply_stiffness, law 8). */
static void operational_damping(const double *K, double zeta, double *Kop)
{
    double lam[6], W[36], f[6];
    jacobi_eigen(K, lam, W, 6);
    for (int k = 0; k < 6; k++)
        f[k] = 2.0 * zeta * sqrt(lam[k] > 0.0 ? lam[k] : 0.0);
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 6; j++) {
            double s = 0.0;
            for (int k = 0; k < 6; k++)
                s += W[i * 6 + k] * f[k] * W[j * 6 + k];
            Kop[i * 6 + j] = s;
        }
}

/* Tool pose (p, R) and world Jacobian J (6 x n, row-major, [v; w]) from Pinocchio's data.J (DJ) and
 * the tip's parent joint placement (RP, TP) after computeJointJacobians: Kinematics.update. With
 * offsets (!plain), the 4x4 pre (reference <- root) and tool (flange -> tool) transforms. */
static void tool_kinematics(const Arg *DJ, const Arg *RP, const Arg *TP, int par, const double *tip_R,
                            const double *tip_t, int n, int plain, const double *pre, const double *tool,
                            double *J, double *p, double *R)
{
    double Rpar[9], tpar[3], Rtip[9], ptip[3];
    load2(RP, Rpar, 3, 3);
    for (int k = 0; k < 3; k++)
        tpar[k] = at1(TP, k);
    for (int i = 0; i < 3; i++) {
        double s = tpar[i];
        for (int k = 0; k < 3; k++)
            s += Rpar[i * 3 + k] * tip_t[k];
        ptip[i] = s;
        for (int j = 0; j < 3; j++) {
            double r = 0.0;
            for (int k = 0; k < 3; k++)
                r += Rpar[i * 3 + k] * tip_R[k * 3 + j];
            Rtip[i * 3 + j] = r;
        }
    }
    for (int c = 0; c < n; c++) {
        if (c < par) {
            double lin[3], ang[3], pxw[3];
            for (int k = 0; k < 3; k++) {
                lin[k] = at2(DJ, k, c);
                ang[k] = at2(DJ, 3 + k, c);
            }
            cross(ptip, ang, pxw);
            for (int k = 0; k < 3; k++) {
                J[k * n + c] = lin[k] - pxw[k];
                J[(3 + k) * n + c] = ang[k];
            }
        } else {
            for (int k = 0; k < 6; k++)
                J[k * n + c] = 0.0;
        }
    }
    if (plain) {
        memcpy(p, ptip, 3 * sizeof(double));
        memcpy(R, Rtip, 9 * sizeof(double));
    } else {
        double r[3], RT[9];
        for (int i = 0; i < 3; i++) {
            r[i] = 0.0;
            for (int k = 0; k < 3; k++)
                r[i] += Rtip[i * 3 + k] * tool[k * 4 + 3];
        }
        double Jl[6 * NMAX];
        for (int c = 0; c < n; c++) {     /* v + w x r = v - r x w */
            double ang[3] = {J[3 * n + c], J[4 * n + c], J[5 * n + c]}, rxw[3];
            cross(r, ang, rxw);
            for (int k = 0; k < 3; k++) {
                Jl[k * n + c] = J[k * n + c] - rxw[k];
                Jl[(3 + k) * n + c] = ang[k];
            }
        }
        rotate_jacobian(pre, 4, 1, Jl, J, n);      /* the rotation block of the 4 x 4 pre-transform */
        for (int i = 0; i < 3; i++) {
            double s = 0.0;
            for (int k = 0; k < 3; k++)
                s += pre[i * 4 + k] * (ptip[k] + r[k]);
            p[i] = s + pre[i * 4 + 3];
            for (int j = 0; j < 3; j++) {
                double u = 0.0;
                for (int k = 0; k < 3; k++)
                    u += Rtip[i * 3 + k] * tool[k * 4 + j];
                RT[i * 3 + j] = u;
            }
        }
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                double u = 0.0;
                for (int k = 0; k < 3; k++)
                    u += pre[i * 4 + k] * RT[k * 3 + j];
                R[i * 3 + j] = u;
            }
    }

}

/* ------------------------------------------------------------------ the kernel object */
enum { P_DATA_J, P_R_PAR, P_T_PAR, P_G, P_M, P_NLE, P_S, P_E, P_W, P_TAU, P_WRENCH, P_P, P_R, P_LAST_Q,
       P_LAST_RAW, P_RAW, P_ELBOW, NPERS };
enum { A_Q, A_QDOT, A_KP, A_KV, A_KOP, A_KCD, A_TLIM, A_RLIM, A_PD, A_RD, A_PRE, A_TOOL, A_QLO, A_QHI, A_VMAX,
       A_QD, A_BIN, A_BOUT, A_LRAW, A_NSK, A_NSD, A_NSR, A_JLLO, A_JLHI, A_JLK, A_JLD, A_FP, A_PC, A_RC, A_POUT,
       A_ROUT, A_FK, A_KC, A_KOUT, A_KOPOUT, NARGS };
/* the command filter's state buffers (command_filter.py): the target path ... */
enum { FP_P0 = 0, FP_DP = 3, FP_LEN = 6, FP_R0 = 7, FP_W = 16, FP_ANGLE = 19, FP_SP = 20, FP_SR = 21, FP_SIZE = 22 };
/* ... and the stiffness path */
enum { FK_K0 = 0, FK_D = 36, FK_RATIO = 72, FK_REL = 73, FK_S = 74, FK_SIZE = 75 };
/* bits of the cycle's feature flags */
enum { F_POSE_ARRIVED = 1, F_STIFFNESS_ARRIVED = 2, F_NULL_SPACE_DROPPED = 4 };

/* CommandFilter.peek_pose: the target path (state F, command PC, RC) one cycle of dt further:
 * (pd, Rd) and the path parameters (sp, sR); 1 if it arrives (then the command itself). */
static int pose_step(const Arg *F, double dt, double tau, double vlim, double wlim, const Arg *PC, const Arg *RC,
                     double *pd, double *Rd, double *sp_out, double *sR_out)
{
    double len = at1(F, FP_LEN), angle = at1(F, FP_ANGLE);
    double sp = advance(at1(F, FP_SP), dt, tau, vlim, len);
    double sR = advance(at1(F, FP_SR), dt, tau, wlim, angle);
    *sp_out = sp;
    *sR_out = sR;
    if (sp == 1.0 && sR == 1.0) {
        for (int k = 0; k < 3; k++)
            pd[k] = at1(PC, k);
        load2(RC, Rd, 3, 3);
        return 1;
    }
    double wv[3], E[9];
    for (int k = 0; k < 3; k++) {
        pd[k] = at1(F, FP_P0 + k) + sp * at1(F, FP_DP + k);
        wv[k] = sR * at1(F, FP_W + k);
    }
    exp3(wv, E);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double s = 0.0;
            for (int k = 0; k < 3; k++)
                s += at1(F, FP_R0 + i * 3 + k) * E[k * 3 + j];
            Rd[i * 3 + j] = s;
        }
    return 0;
}

typedef struct {
    PyObject_HEAD
    int n;
    int par;                 /* parent joint id of the tip frame (support: columns 0 .. par-1) */
    int elbow[3];            /* joint ids of the shoulder, elbow and wrist points (0: no elbow) */
    double tip_R[9], tip_t[3];
    double v_ref[3], min_elbow_offset, min_reference_offset, null_mode_omega2;
    int friction;            /* 0 none, 1 viscous + Coulomb (tanh), 2 sigmoid */
    double fa[NMAX], fb[NMAX], fc[NMAX], fd[NMAX], vs;
    double last_tau[NMAX], last_t;
    int have_last_tau, have_last_raw;
    Arg p[NPERS];
    Arg a[NARGS];
    /* own gravity (set_gravity): g(q) from data.J and data.oMi, no computeGeneralizedGravity call */
    int own_gravity;
    double mass[NMAX], lever[NMAX * 3], gravity[3];
    Arg jr[NMAX], jt[NMAX];  /* live views of data.oMi[1..n] rotation and translation */
    /* own forward kinematics (set_kinematics; a chain of revolute-z joints): data.oMi and data.J as
     * computeJointJacobians leaves them, computed here (cycle's fk argument), in fk_* behind Args */
    int own_fk;
    double pl_R[NMAX][9], pl_t[NMAX][3];   /* model.jointPlacements[1..n] */
    double fk_R[NMAX][9], fk_t[NMAX][3], fk_J[6 * NMAX];
    Py_ssize_t st_R[2], st_t[1], st_J[2];
    Arg fkR[NMAX], fkT[NMAX], fkJ;
} Kernel;

static void Kernel_dealloc(Kernel *self)
{
    for (int i = 0; i < NMAX; i++) {
        arg_release(&self->jr[i]);
        arg_release(&self->jt[i]);
    }
    for (int i = 0; i < NPERS; i++)
        arg_release(&self->p[i]);
    for (int i = 0; i < NARGS; i++)
        arg_release(&self->a[i]);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int read_vec(PyObject *obj, double *dst, int n, const char *name)
{
    Arg a = {0};
    if (arg_get(&a, obj, 0, name, 1, n, 0) < 0)
        return -1;
    for (int i = 0; i < n; i++)
        dst[i] = at1(&a, i);
    arg_release(&a);
    return 0;
}

/* Kernel(n, par, elbow_ids, tip_R, tip_t, v_ref, min_elbow_offset, min_reference_offset, null_mode_omega2,
 *        friction_kind, fa, fb, fc, fd, smoothing_velocity, views...): see servo/kernel.py. */
static int Kernel_init(Kernel *self, PyObject *args, PyObject *kwds)
{
    int n, par, kind, e0, e1, e2;
    PyObject *tipR, *tipt, *vref, *fa, *fb, *fc, *fd, *views;
    double mine, minr, omega2, vs;
    if (!PyArg_ParseTuple(args, "ii(iii)OOOdddiOOOOdO", &n, &par, &e0, &e1, &e2, &tipR, &tipt, &vref, &mine,
                          &minr, &omega2, &kind, &fa, &fb, &fc, &fd, &vs, &views))
        return -1;
    if (n < 1 || n > NMAX || par < 1 || par > n) {
        PyErr_SetString(PyExc_ValueError, "Kernel: 1 <= n <= 7 joints and 1 <= parent joint <= n");
        return -1;
    }
    self->n = n;
    self->par = par;
    self->elbow[0] = e0;
    self->elbow[1] = e1;
    self->elbow[2] = e2;
    Arg tmp = {0};
    if (arg_get(&tmp, tipR, 0, "tip_R", 2, 3, 3) < 0)
        return -1;
    load2(&tmp, self->tip_R, 3, 3);
    arg_release(&tmp);
    if (read_vec(tipt, self->tip_t, 3, "tip_t") || read_vec(vref, self->v_ref, 3, "v_ref")
        || read_vec(fa, self->fa, n, "fa") || read_vec(fb, self->fb, n, "fb") || read_vec(fc, self->fc, n, "fc")
        || read_vec(fd, self->fd, n, "fd"))
        return -1;
    self->min_elbow_offset = mine;
    self->min_reference_offset = minr;
    self->null_mode_omega2 = omega2;
    self->friction = kind;
    self->vs = vs;
    if (!PyTuple_Check(views) || PyTuple_GET_SIZE(views) != NPERS) {
        PyErr_Format(PyExc_ValueError, "Kernel: views must be a tuple of %d arrays", NPERS);
        return -1;
    }
    static const char *names[NPERS] = {"data.J", "oMi[par].rotation", "oMi[par].translation", "data.g", "data.M",
                                       "data.nle", "shoulder", "elbow", "wrist", "tau", "wrench", "p", "R",
                                       "last_q", "last_raw", "raw", "elbow_out"};
    const int shape[NPERS][3] = {{2, 6, n}, {2, 3, 3}, {1, 3, 0}, {1, n, 0}, {2, n, n}, {1, n, 0}, {1, 3, 0},
                                 {1, 3, 0}, {1, 3, 0}, {1, n, 0}, {1, 6, 0}, {1, 3, 0}, {2, 3, 3}, {1, n, 0},
                                 {1, n, 0}, {1, n, 0}, {1, 3, 0}};
    for (int i = 0; i < NPERS; i++)
        if (arg_get(&self->p[i], PyTuple_GET_ITEM(views, i), i >= P_TAU, names[i], shape[i][0], shape[i][1],
                    shape[i][2]) < 0)
            return -1;
    self->have_last_tau = 0;
    self->have_last_raw = 0;
    self->last_t = 0.0;
    self->own_gravity = 0;
    self->own_fk = 0;
    return 0;
}

/* Rate limit against the last command (dt = t - last t, clamped at 0), torque limit, non-finite -> 0.
 * Same semantics as servo.py `_limit_fast`. Updates the limit state. */
static PyObject *apply_limits(Kernel *self, const double *raw, double t, const Arg *tlim, const Arg *rlim)
{
    int n = self->n;
    double *tau = ptr1(&self->p[P_TAU], 0);
    Arg *lr = &self->p[P_LAST_RAW];
    for (int i = 0; i < n; i++)
        *ptr1(lr, i) = raw[i];
    self->have_last_raw = 1;
    double dt = self->have_last_tau ? t - self->last_t : 0.0;
    double d = dt > 0.0 ? dt : 0.0;
    long sat = 0, rate = 0;
    for (int i = 0; i < n; i++) {
        double x = raw[i];
        if (self->have_last_tau) {
            double r = at1(rlim, i);
            double step = r != INFINITY ? r * d : INFINITY;
            double lo = self->last_tau[i] - step, hi = self->last_tau[i] + step;
            if (x < lo) {
                x = lo;
                rate |= 1L << i;
            } else if (x > hi) {
                x = hi;
                rate |= 1L << i;
            }
        }
        double lim = at1(tlim, i);
        if (x > lim || x < -lim) {
            x = x > 0 ? lim : -lim;
            sat |= 1L << i;
        }
        tau[i] = x - x == 0.0 ? x : 0.0;
    }
    for (int i = 0; i < n; i++)
        self->last_tau[i] = tau[i];
    self->have_last_tau = 1;
    self->last_t = t;
    return Py_BuildValue("ll", sat, rate);
}

static double get_double(PyObject *o, int *err)
{
    double v = PyFloat_AsDouble(o);
    if (v == -1.0 && PyErr_Occurred())
        *err = 1;
    return v;
}

/* limit(raw, t, torque_limit, torque_rate_limit) -> (saturated mask, rate-limited mask) */
static PyObject *Kernel_limit(Kernel *self, PyObject *const *args, Py_ssize_t nargs)
{
    int n = self->n, err = 0;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "limit(raw, t, torque_limit, torque_rate_limit)");
        return NULL;
    }
    Arg rawa = {0};
    if (arg_get(&rawa, args[0], 0, "raw", 1, n, 0) < 0)
        return NULL;
    double raw[NMAX];
    for (int i = 0; i < n; i++)
        raw[i] = at1(&rawa, i);
    arg_release(&rawa);
    double t = get_double(args[1], &err);
    if (err || arg_get(&self->a[A_TLIM], args[2], 0, "torque_limit", 1, n, 0) < 0
        || arg_get(&self->a[A_RLIM], args[3], 0, "torque_rate_limit", 1, n, 0) < 0)
        return NULL;
    return apply_limits(self, raw, t, &self->a[A_TLIM], &self->a[A_RLIM]);
}

/* reset(): forget the limit state (no last command). */
/* Generalized gravity g(q) = -sum_i m_i J_ci^T a_g of the chain, from what computeJointJacobians (or
 * computeAllTerms) left in data: body i's centre of mass c_i = oMi[i] lever_i (world), and the velocity
 * of c_i per unit of joint j (j <= i, the chain's support) = v_j + w_j x c_i, (v_j; w_j) column j of
 * data.J (world frame, at the origin). Pinocchio's computeGeneralizedGravity (RNEA) gives the same to
 * rounding (~1e-15 relative); test/test_servo_fast_path.py holds the cycle to 1e-12 against it. */
static void own_gravity(const Kernel *self, const Arg *J, const Arg *jr, const Arg *jt, double *g)
{
    const int n = self->n;
    double f[NMAX][3], c[NMAX][3];
    for (int i = 0; i < n; i++) {
        const double *l = &self->lever[3 * i];
        for (int r = 0; r < 3; r++) {
            c[i][r] = at1(&jt[i], r) + at2(&jr[i], r, 0) * l[0] + at2(&jr[i], r, 1) * l[1]
                      + at2(&jr[i], r, 2) * l[2];
            f[i][r] = self->mass[i] * self->gravity[r];
        }
    }
    for (int j = 0; j < n; j++) {
        double v[3], w[3], s = 0.0;
        for (int r = 0; r < 3; r++) {
            v[r] = at2(J, r, j);
            w[r] = at2(J, 3 + r, j);
        }
        for (int i = j; i < n; i++) {
            double u[3];
            cross(w, c[i], u);
            s += f[i][0] * (v[0] + u[0]) + f[i][1] * (v[1] + u[1]) + f[i][2] * (v[2] + u[2]);
        }
        g[j] = -s;
    }
}

/* set_gravity(masses, levers, gravity, rotations, translations): the cycle computes g(q) itself (see
 * own_gravity) from then on; masses (n), levers (n x 3, each body's centre of mass in its joint frame),
 * gravity (3, model.gravity.linear), rotations / translations: tuples of the n live views of
 * data.oMi[1..n]. */
static PyObject *Kernel_set_gravity(Kernel *self, PyObject *args)
{
    const int n = self->n;
    PyObject *masses, *levers, *grav, *rots, *trs;
    if (!PyArg_ParseTuple(args, "OOOOO", &masses, &levers, &grav, &rots, &trs))
        return NULL;
    if (!PyTuple_Check(rots) || !PyTuple_Check(trs) || PyTuple_GET_SIZE(rots) != n || PyTuple_GET_SIZE(trs) != n) {
        PyErr_Format(PyExc_ValueError, "set_gravity: rotations and translations must be tuples of %d arrays", n);
        return NULL;
    }
    Arg tmp = {0};
    if (read_vec(masses, self->mass, n, "masses") || read_vec(grav, self->gravity, 3, "gravity"))
        return NULL;
    if (arg_get(&tmp, levers, 0, "levers", 2, n, 3) < 0)
        return NULL;
    load2(&tmp, self->lever, n, 3);
    arg_release(&tmp);
    for (int i = 0; i < n; i++)
        if (arg_get(&self->jr[i], PyTuple_GET_ITEM(rots, i), 0, "oMi rotation", 2, 3, 3) < 0
            || arg_get(&self->jt[i], PyTuple_GET_ITEM(trs, i), 0, "oMi translation", 1, 3, 0) < 0)
            return NULL;
    self->own_gravity = 1;
    Py_RETURN_NONE;
}

/* Forward kinematics of the chain of revolute-z joints at q, as computeJointJacobians computes it:
 * liMi = placement_j * Rz(q_j), oMi[j] = oMi[j-1] * liMi, data.J column j = oMi[j].act(S) with S the
 * unit angular velocity about the joint's z: (t_j x w_j; w_j), w_j = R_j e_z (world frame, at the
 * origin). Into fk_R, fk_t, fk_J (the same to rounding). */
static void own_fk(Kernel *self, const double *q)
{
    const int n = self->n;
    double Rp[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, tp[3] = {0, 0, 0};
    for (int j = 0; j < n; j++) {
        const double *PR = self->pl_R[j], *Pt = self->pl_t[j];
        double c = cos(q[j]), s = sin(q[j]);
        double L[9];                         /* placement rotation * Rz(q) */
        for (int r = 0; r < 3; r++) {
            L[r * 3 + 0] = PR[r * 3 + 0] * c + PR[r * 3 + 1] * s;
            L[r * 3 + 1] = -PR[r * 3 + 0] * s + PR[r * 3 + 1] * c;
            L[r * 3 + 2] = PR[r * 3 + 2];
        }
        double *R = self->fk_R[j], *t = self->fk_t[j];
        for (int r = 0; r < 3; r++) {
            for (int k = 0; k < 3; k++)
                R[r * 3 + k] = Rp[r * 3 + 0] * L[0 * 3 + k] + Rp[r * 3 + 1] * L[1 * 3 + k] + Rp[r * 3 + 2] * L[2 * 3 + k];
            t[r] = Rp[r * 3 + 0] * Pt[0] + Rp[r * 3 + 1] * Pt[1] + Rp[r * 3 + 2] * Pt[2] + tp[r];
        }
        double w[3] = {R[2], R[5], R[8]}, v[3];
        cross(t, w, v);
        for (int r = 0; r < 3; r++) {
            self->fk_J[r * n + j] = v[r];
            self->fk_J[(3 + r) * n + j] = w[r];
        }
        memcpy(Rp, R, sizeof Rp);
        memcpy(tp, t, sizeof tp);
    }
}

static void fake_arg(Arg *a, double *buf, Py_ssize_t *strides, int ndim)
{
    memset(a, 0, sizeof *a);
    a->view.buf = buf;
    a->view.strides = strides;
    a->view.ndim = ndim;
}

/* set_kinematics(rotations, translations): model.jointPlacements[1..n] (n x 3 x 3, n x 3) of a chain of
 * revolute-z joints; then a cycle with fk true computes data.oMi and data.J itself (own_fk). */
static PyObject *Kernel_set_kinematics(Kernel *self, PyObject *args)
{
    const int n = self->n;
    PyObject *rots, *trs;
    if (!PyArg_ParseTuple(args, "OO", &rots, &trs))
        return NULL;
    if (!PyTuple_Check(rots) || !PyTuple_Check(trs) || PyTuple_GET_SIZE(rots) != n || PyTuple_GET_SIZE(trs) != n) {
        PyErr_Format(PyExc_ValueError, "set_kinematics: rotations and translations must be tuples of %d arrays", n);
        return NULL;
    }
    for (int j = 0; j < n; j++) {
        Arg tmp = {0};
        if (arg_get(&tmp, PyTuple_GET_ITEM(rots, j), 0, "placement rotation", 2, 3, 3) < 0)
            return NULL;
        load2(&tmp, self->pl_R[j], 3, 3);
        arg_release(&tmp);
        if (read_vec(PyTuple_GET_ITEM(trs, j), self->pl_t[j], 3, "placement translation"))
            return NULL;
    }
    self->st_R[0] = 3 * sizeof(double), self->st_R[1] = sizeof(double);
    self->st_t[0] = sizeof(double);
    self->st_J[0] = n * sizeof(double), self->st_J[1] = sizeof(double);
    for (int j = 0; j < n; j++) {
        fake_arg(&self->fkR[j], self->fk_R[j], self->st_R, 2);
        fake_arg(&self->fkT[j], self->fk_t[j], self->st_t, 1);
    }
    fake_arg(&self->fkJ, self->fk_J, self->st_J, 2);
    self->own_fk = 1;
    Py_RETURN_NONE;
}

static PyObject *Kernel_reset(Kernel *self, PyObject *unused)
{
    self->have_last_tau = 0;
    self->have_last_raw = 0;
    Py_RETURN_NONE;
}

/* cycle(law, q, qdot, t, Kp, kv, Kop, Kcd, torque_limit, rate_limit, max_translation, max_rotation,
 *       p_d, R_d, tool_frame, plain, pre, tool, q_lo, q_hi, v_max, ks, kd, jsd, zeta, elbow_target,
 *       q_d, B_in, B_out, recompute_B, limit_now, features)
 * features: None (all off, nothing pending) or the tuple
 *      (ns_on, ns_k, ns_d, ns_rest, jl_on, jl_lo, jl_hi, jl_k, jl_d,
 *       pose_state or None, dt, target_tau, velocity_limit, angular_velocity_limit, p_c, R_c, p_out, R_out,
 *       stiffness_state or None, stiffness_tau, K_c, K_out, Kop_out or None)
 * -> int code (nothing changed: run the Python path) or
 *    (clamped, saturated mask, rate mask, joint-limit mask, feature flags F_*).
 * Null-space stiffness (ns_on; needs data.M) and joint-limit avoidance (jl_on) add their torques to
 * the law's; a pose / stiffness state (command_filter.py's path, FP_* / FK_*) moves the applied target
 * / stiffness one cycle of dt s toward p_c, R_c / K_c (written to p_out, R_out / K_out and the state's
 * path parameters on success); Kop_out: law (8)'s damping recomputed from this cycle's stiffness. */
static PyObject *Kernel_cycle(Kernel *self, PyObject *const *args, Py_ssize_t nargs)
{
    const int n = self->n;
    int err = 0;
    if (nargs != 33) {
        PyErr_SetString(PyExc_TypeError, "cycle() takes 33 arguments");
        return NULL;
    }
    long law = PyLong_AsLong(args[0]);
    if (law == -1 && PyErr_Occurred())
        return NULL;
    Arg *A = self->a;
    if (arg_get(&A[A_Q], args[1], 0, "q", 1, n, 0) < 0 || arg_get(&A[A_QDOT], args[2], 0, "qdot", 1, n, 0) < 0)
        return NULL;
    double t = get_double(args[3], &err);
    double max_tr = get_double(args[10], &err), max_rot = get_double(args[11], &err);
    long tool_frame = PyLong_AsLong(args[14]), plain = PyLong_AsLong(args[15]);
    double ks = get_double(args[21], &err), kd = get_double(args[22], &err), jsd = get_double(args[23], &err);
    double zeta = get_double(args[24], &err), elbow_target = get_double(args[25], &err);
    long recompute_B = PyLong_AsLong(args[29]), limit_now = PyLong_AsLong(args[30]);
    if (err || PyErr_Occurred())
        return NULL;
    if (arg_get(&A[A_KP], args[4], 0, "Kp", 2, 6, 6) < 0 || arg_get(&A[A_KV], args[5], 0, "kv", 1, n, 0) < 0
        || arg_get(&A[A_TLIM], args[8], 0, "torque_limit", 1, n, 0) < 0
        || arg_get(&A[A_RLIM], args[9], 0, "torque_rate_limit", 1, n, 0) < 0
        || arg_get(&A[A_PD], args[12], 0, "p_d", 1, 3, 0) < 0 || arg_get(&A[A_RD], args[13], 0, "R_d", 2, 3, 3) < 0
        || arg_get(&A[A_QLO], args[18], 0, "q_lo", 1, n, 0) < 0 || arg_get(&A[A_QHI], args[19], 0, "q_hi", 1, n, 0) < 0
        || arg_get(&A[A_VMAX], args[20], 0, "v_max", 1, n, 0) < 0)
        return NULL;
    if (law == 8 && arg_get(&A[A_KOP], args[6], 0, "operational_damping", 2, 6, 6) < 0)
        return NULL;
    if (law == 9 && arg_get(&A[A_KCD], args[7], 0, "cartesian_damping", 2, 6, 6) < 0)
        return NULL;
    if (!plain && (arg_get(&A[A_PRE], args[16], 0, "pre", 2, 4, 4) < 0
                   || arg_get(&A[A_TOOL], args[17], 0, "tool", 2, 4, 4) < 0))
        return NULL;
    if (law == 2 && arg_get(&A[A_QD], args[26], 0, "q_d", 1, n, 0) < 0)
        return NULL;
    if (law == 11) {
        if (arg_get(&A[A_BOUT], args[28], 1, "B_out", 2, n, n) < 0)
            return NULL;
        if (!recompute_B && arg_get(&A[A_BIN], args[27], 0, "B_in", 2, n, n) < 0)
            return NULL;
    }

    /* --- input guards (the Python path words the reason) */
    double q[NMAX], v[NMAX];
    for (int i = 0; i < n; i++) {
        q[i] = at1(&A[A_Q], i);
        v[i] = at1(&A[A_QDOT], i);
        if (!isfinite(q[i]) || !isfinite(v[i]) || !(q[i] >= at1(&A[A_QLO], i)) || !(q[i] <= at1(&A[A_QHI], i))
            || !(fabs(v[i]) <= at1(&A[A_VMAX], i)))
            return PyLong_FromLong(BAD_INPUT);
    }
    if (!isfinite(t))
        return PyLong_FromLong(BAD_INPUT);
    /* args[32]: the kinematics from own_fk instead of the views of data (no computeJointJacobians call) */
    int fk = PyObject_IsTrue(args[32]);
    if (fk < 0)
        return NULL;
    if (fk && !self->own_fk) {
        PyErr_SetString(PyExc_ValueError, "cycle: fk without set_kinematics");
        return NULL;
    }
    Arg Pfk[NPERS];
    if (fk) {
        own_fk(self, q);
        memcpy(Pfk, self->p, sizeof Pfk);
        Pfk[P_DATA_J] = self->fkJ;
        Pfk[P_R_PAR] = self->fkR[self->par - 1];
        Pfk[P_T_PAR] = self->fkT[self->par - 1];
        if (self->elbow[0] > 0) {
            Pfk[P_S] = self->fkT[self->elbow[0] - 1];
            Pfk[P_E] = self->fkT[self->elbow[1] - 1];
            Pfk[P_W] = self->fkT[self->elbow[2] - 1];
        }
    }

    /* --- features (issue 15): null space, joint limits, command filter (args[31]: a tuple or None) */
    long ns_on = 0, jl_on = 0;
    double fdt = 0.0, tau_t = 0.0, vlim = 0.0, wlim = 0.0, tau_k = 0.0;
    int pose_f = 0, stiff_f = 0, kop_f = 0;
    if (args[31] != Py_None) {
        if (!PyTuple_Check(args[31]) || PyTuple_GET_SIZE(args[31]) != NFEATURES) {
            PyErr_Format(PyExc_TypeError, "cycle: features must be None or a tuple of %d items", NFEATURES);
            return NULL;
        }
        PyObject *const *fa = &PyTuple_GET_ITEM(args[31], 0);
        ns_on = PyObject_IsTrue(fa[0]);
        jl_on = PyObject_IsTrue(fa[4]);
        fdt = get_double(fa[10], &err), tau_t = get_double(fa[11], &err);
        vlim = get_double(fa[12], &err), wlim = get_double(fa[13], &err);
        tau_k = get_double(fa[19], &err);
        pose_f = fa[9] != Py_None, stiff_f = fa[18] != Py_None, kop_f = fa[22] != Py_None;
        if (err || ns_on < 0 || jl_on < 0 || PyErr_Occurred())
            return NULL;
        if (ns_on && (arg_get(&A[A_NSK], fa[1], 0, "ns_k", 1, n, 0) < 0
                      || arg_get(&A[A_NSD], fa[2], 0, "ns_d", 1, n, 0) < 0
                      || arg_get(&A[A_NSR], fa[3], 0, "ns_rest", 1, n, 0) < 0))
            return NULL;
        if (jl_on && (arg_get(&A[A_JLLO], fa[5], 0, "jl_lo", 1, n, 0) < 0
                      || arg_get(&A[A_JLHI], fa[6], 0, "jl_hi", 1, n, 0) < 0
                      || arg_get(&A[A_JLK], fa[7], 0, "jl_k", 1, n, 0) < 0
                      || arg_get(&A[A_JLD], fa[8], 0, "jl_d", 1, n, 0) < 0))
            return NULL;
        if (pose_f && (arg_get(&A[A_FP], fa[9], 1, "pose_state", 1, FP_SIZE, 0) < 0
                       || arg_get(&A[A_PC], fa[14], 0, "p_c", 1, 3, 0) < 0
                       || arg_get(&A[A_RC], fa[15], 0, "R_c", 2, 3, 3) < 0
                       || arg_get(&A[A_POUT], fa[16], 1, "p_out", 1, 3, 0) < 0
                       || arg_get(&A[A_ROUT], fa[17], 1, "R_out", 2, 3, 3) < 0))
            return NULL;
        if (stiff_f && (arg_get(&A[A_FK], fa[18], 1, "stiffness_state", 1, FK_SIZE, 0) < 0
                        || arg_get(&A[A_KC], fa[20], 0, "K_c", 2, 6, 6) < 0
                        || arg_get(&A[A_KOUT], fa[21], 1, "K_out", 2, 6, 6) < 0))
            return NULL;
        if (kop_f && arg_get(&A[A_KOPOUT], fa[22], 1, "Kop_out", 2, 6, 6) < 0)
            return NULL;
    }
    long fflags = 0;
    double pd[3], Rd[9], sp = 0.0, sR = 0.0;
    if (pose_f) {                 /* CommandFilter.step_pose */
        if (pose_step(&A[A_FP], fdt, tau_t, vlim, wlim, &A[A_PC], &A[A_RC], pd, Rd, &sp, &sR))
            fflags |= F_POSE_ARRIVED;
    } else {
        for (int k = 0; k < 3; k++)
            pd[k] = at1(&A[A_PD], k);
        load2(&A[A_RD], Rd, 3, 3);
    }
    double Kp[36], sK = 0.0;
    if (stiff_f) {                /* CommandFilter.step_stiffness */
        const Arg *F = &A[A_FK];
        double ratio = at1(F, FK_RATIO), rel = at1(F, FK_REL), s = at1(F, FK_S);
        double step = lag_gain(fdt, tau_k) * (1.0 - s);
        if (ratio > 0.0 && step * ratio > fdt)
            step = fdt / ratio;
        s += step;
        if ((1.0 - s) * rel <= SNAP_STIFFNESS || s >= 1.0) {
            fflags |= F_STIFFNESS_ARRIVED;
            load2(&A[A_KC], Kp, 6, 6);
        } else {
            for (int k = 0; k < 36; k++)
                Kp[k] = at1(F, FK_K0 + k) + s * at1(F, FK_D + k);
        }
        sK = s;
    } else {
        load2(&A[A_KP], Kp, 6, 6);
    }
    double Kop_new[36];
    if (kop_f)                    /* servo._apply_stiffness: law (8)'s damping from this cycle's stiffness */
        operational_damping(Kp, zeta, Kop_new);

    /* --- tool pose and Jacobian (kinematics: Kinematics.update) */
    const Arg *P = fk ? Pfk : self->p;
    double J[6 * NMAX], p[3], R[9], pre[16], tool[16];   /* world Jacobian of the tool point, [v; w] */
    if (!plain) {
        load2(&A[A_PRE], pre, 4, 4);
        load2(&A[A_TOOL], tool, 4, 4);
    }
    tool_kinematics(&P[P_DATA_J], &P[P_R_PAR], &P[P_T_PAR], self->par, self->tip_R, self->tip_t, n, (int)plain,
                    pre, tool, J, p, R);

    /* --- pose error x_d - x (pose_error.py), clamp (Limits.clamp_error), Jacobian in the error frame */
    double e[6], Rerr[9];
    double dp[3] = {pd[0] - p[0], pd[1] - p[1], pd[2] - p[2]};
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double s = 0.0;
            for (int k = 0; k < 3; k++)
                s += tool_frame ? R[k * 3 + i] * Rd[k * 3 + j] : Rd[i * 3 + k] * R[j * 3 + k];
            Rerr[i * 3 + j] = s;
        }
    if (tool_frame) {
        for (int i = 0; i < 3; i++)
            e[i] = R[0 * 3 + i] * dp[0] + R[1 * 3 + i] * dp[1] + R[2 * 3 + i] * dp[2];
    } else {
        memcpy(e, dp, sizeof dp);
    }
    if (log3(Rerr, e + 3))
        return PyLong_FromLong(SINGULAR_LOG);
    int clamped = 0;
    double nt = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
    if (nt > max_tr) {
        double s = max_tr / nt;
        e[0] *= s, e[1] *= s, e[2] *= s;
        clamped = 1;
    }
    double nr = sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5]);
    if (nr > max_rot) {
        double s = max_rot / nr;
        e[3] *= s, e[4] *= s, e[5] *= s;
        clamped = 1;
    }
    double Je[6 * NMAX];
    if (tool_frame) {
        rotate_jacobian(R, 1, 3, J, Je, n);         /* R^T: the Jacobian in tool axes */
    } else {
        memcpy(Je, J, sizeof(double) * 6 * n);
    }

    /* --- elbow angle and its Jacobian row (self_motion.py ElbowAngle.evaluate) */
    int needs_elbow = (law == 7 || law == 11) && self->elbow[0] > 0;
    double je[NMAX], e_psi = 0.0, psi = 0.0, na = 0.0, nrr = 0.0;
    if (needs_elbow) {
        double S[3], E[3], Wp[3];
        for (int k = 0; k < 3; k++) {
            S[k] = at1(&P[P_S], k);
            E[k] = at1(&P[P_E], k);
            Wp[k] = at1(&P[P_W], k);
        }
        double vx = self->v_ref[0], vy = self->v_ref[1], vz = self->v_ref[2];
        double wx = Wp[0] - S[0], wy = Wp[1] - S[1], wz = Wp[2] - S[2];
        double nw = sqrt(wx * wx + wy * wy + wz * wz);
        double ux = wx / nw, uy = wy / nw, uz = wz / nw;
        double dx = E[0] - S[0], dy = E[1] - S[1], dz = E[2] - S[2];
        double du = dx * ux + dy * uy + dz * uz;
        double ax = dx - du * ux, ay = dy - du * uy, az = dz - du * uz;
        double vu = vx * ux + vy * uy + vz * uz;
        double rx = vx - vu * ux, ry = vy - vu * uy, rz = vz - vu * uz;
        double na2 = ax * ax + ay * ay + az * az, nr2 = rx * rx + ry * ry + rz * rz;
        na = sqrt(na2);
        nrr = sqrt(nr2);
        if (!(na >= self->min_elbow_offset) || !(nrr >= self->min_reference_offset) || na2 < 1e-18 || nr2 < 1e-18)
            return PyLong_FromLong(ELBOW_UNHEALTHY);
        double cx = ry * az - rz * ay, cy = rz * ax - rx * az, cz = rx * ay - ry * ax;
        psi = atan2(ux * cx + uy * cy + uz * cz, rx * ax + ry * ay + rz * az);
        double c[3] = {(uy * az - uz * ay) / na2, (uz * ax - ux * az) / na2, (ux * ay - uy * ax) / na2};
        double k_ref = vu / (nr2 * nw), k_e = du / nw;
        double g[3] = {-k_e * c[0] + k_ref * (uy * rz - uz * ry), -k_e * c[1] + k_ref * (uz * rx - ux * rz),
                       -k_e * c[2] + k_ref * (ux * ry - uy * rx)};
        const double *pts[3] = {S, E, Wp};
        double coef[3][3];
        for (int k = 0; k < 3; k++) {
            coef[0][k] = -(c[k] + g[k]);
            coef[1][k] = c[k];
            coef[2][k] = g[k];
        }
        for (int col = 0; col < n; col++) {
            double s = 0.0;
            for (int b = 0; b < 3; b++) {
                if (col >= self->elbow[b])        /* joint id j moves with columns 0 .. j-1 */
                    continue;
                double lin[3], ang[3], pxw[3];
                for (int k = 0; k < 3; k++) {
                    lin[k] = at2(&P[P_DATA_J], k, col);
                    ang[k] = at2(&P[P_DATA_J], 3 + k, col);
                }
                cross(pts[b], ang, pxw);
                for (int k = 0; k < 3; k++)
                    s += coef[b][k] * (lin[k] - pxw[k]);
            }
            je[col] = s;
        }
        double d = elbow_target - psi;
        e_psi = atan2(sin(d), cos(d));
    }

    /* --- the law (laws.py), wrench = Kp e */
    double w[6], g[NMAX], fbk[NMAX], Mm[NMAX * NMAX];
    for (int i = 0; i < 6; i++) {
        double s = 0.0;
        for (int k = 0; k < 6; k++)
            s += Kp[i * 6 + k] * e[k];
        w[i] = s;
    }
    if (self->own_gravity)
        own_gravity(self, &P[P_DATA_J], fk ? self->fkR : self->jr, fk ? self->fkT : self->jt, g);
    else
        for (int i = 0; i < n; i++)
            g[i] = at1(&P[P_G], i);
    int needs_M = law == 2 || law == 8 || law == 11 || ns_on;
    if (needs_M)
        for (int i = 0; i < n; i++)
            for (int j = i; j < n; j++)
                Mm[i * n + j] = Mm[j * n + i] = at2(&P[P_M], i, j);   /* CRBA fills the upper triangle */
    double Bnew[NMAX * NMAX];
    int kv_law = law == 6 || law == 7;
    mat_t_vec(Je, w, fbk, 6, n);               /* J^T w, the common first term */
    if (law == 7) {
        double jq = 0.0;
        for (int i = 0; i < n; i++)
            jq += je[i] * v[i];
        double f = ks * e_psi - kd * jq;
        for (int i = 0; i < n; i++)
            fbk[i] += je[i] * f;
    } else if (law == 9) {
        double Kcd[36], f[6];
        load2(&A[A_KCD], Kcd, 6, 6);
        damped_wrench(Je, v, Kcd, w, f, n);
        mat_t_vec(Je, f, fbk, 6, n);
    } else if (law == 11) {
        const double *B;
        if (recompute_B) {
            double K[NMAX * NMAX], KJ[6 * NMAX];
            for (int k = 0; k < 6; k++)
                for (int c = 0; c < n; c++) {
                    double s = 0.0;
                    for (int j = 0; j < 6; j++)
                        s += Kp[k * 6 + j] * Je[j * n + c];
                    KJ[k * n + c] = s;
                }
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) {
                    double s = 0.0;
                    for (int k = 0; k < 6; k++)
                        s += Je[k * n + i] * KJ[k * n + j];
                    if (self->elbow[0] > 0)
                        s += ks * je[i] * je[j];
                    K[i * n + j] = s;
                }
            for (int i = 0; i < n; i++)
                for (int j = i + 1; j < n; j++) {
                    double m = 0.5 * (K[i * n + j] + K[j * n + i]);
                    K[i * n + j] = K[j * n + i] = m;
                }
            if (dynamic_damping(Mm, K, zeta, self->null_mode_omega2, Bnew, n))
                return PyLong_FromLong(NOT_POSDEF);
            B = Bnew;
        } else {
            load2(&A[A_BIN], Bnew, n, n);
            B = Bnew;
        }
        if (self->elbow[0] > 0)
            for (int i = 0; i < n; i++)
                fbk[i] += je[i] * (ks * e_psi);
        for (int i = 0; i < n; i++) {
            double s = 0.0;
            for (int j = 0; j < n; j++)
                s += B[i * n + j] * v[j];
            fbk[i] -= s;
        }
    } else if (law == 8) {
        double L[NMAX * NMAX], X[NMAX * 6], A6[36], L6[36], Kop[36], f[6];
        if (cholesky(Mm, L, n))
            return PyLong_FromLong(NOT_POSDEF);
        for (int k = 0; k < 6; k++) {          /* column k of X = M^-1 J^T */
            double col[NMAX];
            for (int c = 0; c < n; c++)
                col[c] = Je[k * n + c];
            chol_solve(L, col, n);
            for (int c = 0; c < n; c++)
                X[c * 6 + k] = col[c];
        }
        for (int i = 0; i < 6; i++)
            for (int j = 0; j < 6; j++) {
                double s = 0.0;
                for (int c = 0; c < n; c++)
                    s += Je[i * n + c] * X[c * 6 + j];
                A6[i * 6 + j] = s;
            }
        for (int i = 0; i < 6; i++)
            for (int j = i + 1; j < 6; j++) {
                double m = 0.5 * (A6[i * 6 + j] + A6[j * 6 + i]);
                A6[i * 6 + j] = A6[j * 6 + i] = m;
            }
        if (cholesky(A6, L6, 6))
            return PyLong_FromLong(NOT_POSDEF);
        if (kop_f)
            memcpy(Kop, Kop_new, sizeof Kop);
        else
            load2(&A[A_KOP], Kop, 6, 6);
        damped_wrench(Je, v, Kop, w, f, n);
        chol_solve(L6, f, 6);
        double tn[NMAX];
        if (n > 6) {
            double y[6];
            for (int i = 0; i < n; i++)
                tn[i] = -at1(&A[A_KV], i) * v[i];
            for (int k = 0; k < 6; k++) {
                double s = 0.0;
                for (int c = 0; c < n; c++)
                    s += X[c * 6 + k] * tn[c];
                y[k] = s;
            }
            chol_solve(L6, y, 6);
            for (int k = 0; k < 6; k++)
                f[k] -= y[k];
        }
        for (int c = 0; c < n; c++) {
            double s = 0.0;
            for (int k = 0; k < 6; k++)
                s += Je[k * n + c] * f[k];
            fbk[c] = s + (n > 6 ? tn[c] : 0.0) + at1(&P[P_NLE], c) - g[c];
        }
    } else if (law == 2) {
        double dq[NMAX], x6[6], y6[6];
        for (int i = 0; i < n; i++)
            dq[i] = at1(&A[A_QD], i) - q[i];
        for (int k = 0; k < 6; k++) {
            double s = 0.0;
            for (int c = 0; c < n; c++)
                s += Je[k * n + c] * dq[c];
            x6[k] = s;
        }
        for (int k = 0; k < 6; k++) {
            double s = 0.0;
            for (int j = 0; j < 6; j++)
                s += Kp[k * 6 + j] * x6[j];
            y6[k] = s;
        }
        for (int c = 0; c < n; c++) {
            double s = 0.0, mq = 0.0;
            for (int k = 0; k < 6; k++)
                s += Je[k * n + c] * y6[k];
            for (int j = 0; j < n; j++)
                mq += Mm[c * n + j] * v[j];
            fbk[c] = s - jsd * mq;
        }
    } else if (law != 6) {
        PyErr_Format(PyExc_ValueError, "cycle: unknown law %ld", law);
        return NULL;
    }

    /* --- gravity and friction compensation (StiffnessLaw.torque) */
    double raw[NMAX];
    for (int i = 0; i < n; i++) {
        double x = fbk[i];
        if (kv_law)
            x -= at1(&A[A_KV], i) * v[i];
        x += g[i];
        if (self->friction == 1)
            x += self->fc[i] * tanh(v[i] / self->vs) + self->fb[i] * v[i];
        else if (self->friction == 2)
            x += self->fa[i] / (1.0 + exp(-self->fb[i] * (v[i] + self->fc[i]))) - self->fd[i];
        raw[i] = x;
    }

    /* --- null-space stiffness and joint-limit avoidance (servo._add_posture) */
    if (ns_on) {
        double t0[NMAX];
        for (int i = 0; i < n; i++)
            t0[i] = at1(&A[A_NSK], i) * (at1(&A[A_NSR], i) - q[i]) - at1(&A[A_NSD], i) * v[i];
        if (null_space_torque(Mm, J, t0, raw, n))
            fflags |= F_NULL_SPACE_DROPPED;
    }
    long jl_mask = 0;
    if (jl_on)
        for (int i = 0; i < n; i++) {
            double x = q[i], lo = at1(&A[A_JLLO], i), hi = at1(&A[A_JLHI], i);
            double k = at1(&A[A_JLK], i), d = at1(&A[A_JLD], i);
            if (x < lo) {
                raw[i] += k * (lo - x) - d * (v[i] < 0.0 ? v[i] : 0.0);
                jl_mask |= 1L << i;
            } else if (x > hi) {
                raw[i] += -k * (x - hi) - d * (v[i] > 0.0 ? v[i] : 0.0);
                jl_mask |= 1L << i;
            }
        }
    for (int i = 0; i < n; i++)
        if (!isfinite(raw[i]))
            return PyLong_FromLong(NOT_FINITE);

    /* --- success: publish the cycle's quantities (state changes only from here on) */
    Arg *Pw = self->p;
    for (int k = 0; k < 6; k++)
        *ptr1(&Pw[P_WRENCH], k) = w[k];
    for (int k = 0; k < 3; k++) {
        *ptr1(&Pw[P_P], k) = p[k];
        for (int j = 0; j < 3; j++)
            *ptr2(&Pw[P_R], k, j) = R[k * 3 + j];
    }
    for (int i = 0; i < n; i++) {
        *ptr1(&Pw[P_LAST_Q], i) = q[i];
        *ptr1(&Pw[P_RAW], i) = raw[i];
    }
    *ptr1(&Pw[P_ELBOW], 0) = psi;
    *ptr1(&Pw[P_ELBOW], 1) = na;
    *ptr1(&Pw[P_ELBOW], 2) = nrr;
    if (law == 11 && recompute_B)
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                *ptr2(&A[A_BOUT], i, j) = Bnew[i * n + j];
    if (pose_f) {
        Arg *F = &A[A_FP];
        *ptr1(F, FP_SP) = sp;
        *ptr1(F, FP_SR) = sR;
        for (int k = 0; k < 3; k++) {
            *ptr1(&A[A_POUT], k) = pd[k];
            for (int j = 0; j < 3; j++)
                *ptr2(&A[A_ROUT], k, j) = Rd[k * 3 + j];
        }
    }
    if (stiff_f) {
        *ptr1(&A[A_FK], FK_S) = sK;
        for (int i = 0; i < 6; i++)
            for (int j = 0; j < 6; j++)
                *ptr2(&A[A_KOUT], i, j) = Kp[i * 6 + j];
    }
    if (kop_f)
        for (int i = 0; i < 6; i++)
            for (int j = 0; j < 6; j++)
                *ptr2(&A[A_KOPOUT], i, j) = Kop_new[i * 6 + j];
    if (!limit_now)
        return Py_BuildValue("illll", clamped, 0L, 0L, jl_mask, fflags);
    PyObject *flags = apply_limits(self, raw, t, &A[A_TLIM], &A[A_RLIM]);
    if (flags == NULL)
        return NULL;
    PyObject *out = Py_BuildValue("iOOll", clamped, PyTuple_GET_ITEM(flags, 0), PyTuple_GET_ITEM(flags, 1), jl_mask,
                                  fflags);
    Py_DECREF(flags);
    return out;
}

static PyObject *Kernel_have_last_raw(Kernel *self, void *closure)
{
    return PyBool_FromLong(self->have_last_raw);
}

static PyMethodDef Kernel_methods[] = {
    {"cycle", (PyCFunction)(void (*)(void))Kernel_cycle, METH_FASTCALL, "one servo cycle (see servo/kernel.py)"},
    {"limit", (PyCFunction)(void (*)(void))Kernel_limit, METH_FASTCALL, "rate and torque limits of a raw torque"},
    {"reset", (PyCFunction)Kernel_reset, METH_NOARGS, "forget the last command"},
    {"set_gravity", (PyCFunction)Kernel_set_gravity, METH_VARARGS, "compute g(q) in the cycle (see own_gravity)"},
    {"set_kinematics", (PyCFunction)Kernel_set_kinematics, METH_VARARGS,
     "joint placements of a revolute-z chain: the cycle's own forward kinematics (see own_fk)"},
    {NULL, NULL, 0, NULL}};

static PyGetSetDef Kernel_getset[] = {
    {"have_last_raw", (getter)Kernel_have_last_raw, NULL, "a raw torque was limited before", NULL},
    {NULL, NULL, NULL, NULL, NULL}};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "vsa_cubebot_control.servo._servo_kernel.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "compiled servo cycle over live views of one Pinocchio data object",
    .tp_methods = Kernel_methods,
    .tp_getset = Kernel_getset,
    .tp_init = (initproc)Kernel_init,
    .tp_new = PyType_GenericNew,
};

/* ------------------------------------------------------------------ inverse kinematics (ik.py) */
/* ik_solve(jacobians, jacobians_args, data_J, R_par, t_par, tip_R, tip_t, par, plain, pre, tool, p_d, R_d, q,
 *          tol, damping, max_step, max_iter, updated) -> (status, iterations, residual^2)
 * ik.solve_ik's damped-least-squares loop (world-frame error, no elbow row) on q in place: each
 * iteration calls jacobians(*jacobians_args) (pinocchio.computeJointJacobians(model, data, q), the
 * first one skipped if ``updated``: data holds q's kinematics already), reads the tool pose and
 * Jacobian from data (tool_kinematics), e = [p_d - p; log3(R_d R^T)], stops if e.e < tol^2, else
 * q += J^T (J J^T + damping I)^-1 e scaled to a norm of at most max_step. status 0: converged;
 * 1: a rotation error near pi or a matrix that is not positive definite at the current q (the
 * caller goes on with numpy from there); 2: max_iter iterations without converging. */
static PyObject *ik_solve(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    (void)mod;
    if (nargs != 19) {
        PyErr_SetString(PyExc_TypeError, "ik_solve(jacobians, jacobians_args, data_J, R_par, t_par, tip_R, tip_t, "
                        "par, plain, pre, tool, p_d, R_d, q, tol, damping, max_step, max_iter, updated)");
        return NULL;
    }
    enum { I_DJ, I_RP, I_TP, I_TR, I_TT, I_PRE, I_TOOL, I_PD, I_RD, I_Q, NI };
    Arg A[NI] = {{0}};
    PyObject *res = NULL;
    int err = 0;
    long par = PyLong_AsLong(args[7]), plain = PyLong_AsLong(args[8]), max_iter = PyLong_AsLong(args[17]);
    int updated = PyObject_IsTrue(args[18]);
    double tol = get_double(args[14], &err), lam = get_double(args[15], &err), max_step = get_double(args[16], &err);
    if (err || PyErr_Occurred() || updated < 0)
        return NULL;
    if (PyObject_GetBuffer(args[13], &A[I_Q].view, PyBUF_STRIDES) < 0)
        return NULL;
    Py_ssize_t n = A[I_Q].view.ndim == 1 ? A[I_Q].view.shape[0] : -1;
    PyBuffer_Release(&A[I_Q].view);
    if (n < 1 || n > NMAX || par < 0 || par > n) {
        PyErr_SetString(PyExc_ValueError, "ik_solve: q must hold 1 to 7 joint positions, par at most their number");
        return NULL;
    }
    if (arg_get(&A[I_DJ], args[2], 0, "data_J", 2, 6, n) < 0 || arg_get(&A[I_RP], args[3], 0, "R_par", 2, 3, 3) < 0
        || arg_get(&A[I_TP], args[4], 0, "t_par", 1, 3, 0) < 0 || arg_get(&A[I_TR], args[5], 0, "tip_R", 2, 3, 3) < 0
        || arg_get(&A[I_TT], args[6], 0, "tip_t", 1, 3, 0) < 0 || arg_get(&A[I_PD], args[11], 0, "p_d", 1, 3, 0) < 0
        || arg_get(&A[I_RD], args[12], 0, "R_d", 2, 3, 3) < 0 || arg_get(&A[I_Q], args[13], 1, "q", 1, n, 0) < 0
        || (!plain && (arg_get(&A[I_PRE], args[9], 0, "pre", 2, 4, 4) < 0
                       || arg_get(&A[I_TOOL], args[10], 0, "tool", 2, 4, 4) < 0)))
        goto done;
    double tip_R[9], tip_t[3], pre[16], tool[16], Rd[9], pd[3];
    load2(&A[I_TR], tip_R, 3, 3);
    load2(&A[I_RD], Rd, 3, 3);
    for (int k = 0; k < 3; k++) {
        tip_t[k] = at1(&A[I_TT], k);
        pd[k] = at1(&A[I_PD], k);
    }
    if (!plain) {
        load2(&A[I_PRE], pre, 4, 4);
        load2(&A[I_TOOL], tool, 4, 4);
    }
    const double tol2 = tol * tol;
    double r2 = INFINITY;
    long it = 0, status = 2;
    for (; it < max_iter; it++) {
        if (it || !updated) {
            PyObject *r = PyObject_Call(args[0], args[1], NULL);
            if (r == NULL)
                goto done;
            Py_DECREF(r);
        }
        double J[6 * NMAX], p[3], R[9], E[9], e[6];
        tool_kinematics(&A[I_DJ], &A[I_RP], &A[I_TP], (int)par, tip_R, tip_t, (int)n, (int)plain, pre, tool, J, p, R);
        for (int i = 0; i < 3; i++) {
            e[i] = pd[i] - p[i];
            for (int j = 0; j < 3; j++)      /* R_d R^T */
                E[i * 3 + j] = Rd[i * 3] * R[j * 3] + Rd[i * 3 + 1] * R[j * 3 + 1] + Rd[i * 3 + 2] * R[j * 3 + 2];
        }
        if (log3(E, e + 3) < 0) {
            status = 1;
            break;
        }
        r2 = 0.0;
        for (int i = 0; i < 6; i++)
            r2 += e[i] * e[i];
        if (r2 < tol2) {
            status = 0;
            break;
        }
        double G[36], L[36], step[NMAX], norm = 0.0;
        for (int i = 0; i < 6; i++)
            for (int j = 0; j < 6; j++) {
                double sum = i == j ? lam : 0.0;
                for (int k = 0; k < n; k++)
                    sum += J[i * n + k] * J[j * n + k];
                G[i * 6 + j] = sum;
            }
        if (cholesky(G, L, 6) < 0) {
            status = 1;
            break;
        }
        chol_solve(L, e, 6);
        mat_t_vec(J, e, step, 6, (int)n);
        for (int k = 0; k < n; k++)
            norm += step[k] * step[k];
        norm = sqrt(norm);
        double scale = norm > max_step ? max_step / norm : 1.0;
        for (int k = 0; k < n; k++)
            *ptr1(&A[I_Q], k) += scale * step[k];
    }
    res = Py_BuildValue("lld", status, it, r2);
done:
    for (int i = 0; i < NI; i++)
        arg_release(&A[i]);
    return res;
}

/* pose_step(pose_state, dt, tau, velocity_limit, angular_velocity_limit, p_c, R_c, p_out, R_out)
 *   -> (s_p, s_R): CommandFilter.peek_pose in C (the cycle's own target step, for law (2)'s IK). */
static PyObject *py_pose_step(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    (void)mod;
    if (nargs != 9) {
        PyErr_SetString(PyExc_TypeError, "pose_step(pose_state, dt, tau, velocity_limit, angular_velocity_limit, "
                        "p_c, R_c, p_out, R_out)");
        return NULL;
    }
    Arg A[5] = {{0}};
    PyObject *res = NULL;
    int err = 0;
    double dt = get_double(args[1], &err), tau = get_double(args[2], &err), vlim = get_double(args[3], &err),
           wlim = get_double(args[4], &err);
    if (err)
        return NULL;
    if (arg_get(&A[0], args[0], 0, "pose_state", 1, FP_SIZE, 0) < 0 || arg_get(&A[1], args[5], 0, "p_c", 1, 3, 0) < 0
        || arg_get(&A[2], args[6], 0, "R_c", 2, 3, 3) < 0 || arg_get(&A[3], args[7], 1, "p_out", 1, 3, 0) < 0
        || arg_get(&A[4], args[8], 1, "R_out", 2, 3, 3) < 0)
        goto done;
    double pd[3], Rd[9], sp, sR;
    pose_step(&A[0], dt, tau, vlim, wlim, &A[1], &A[2], pd, Rd, &sp, &sR);
    for (int i = 0; i < 3; i++) {
        *ptr1(&A[3], i) = pd[i];
        for (int j = 0; j < 3; j++)
            *ptr2(&A[4], i, j) = Rd[i * 3 + j];
    }
    res = Py_BuildValue("dd", sp, sR);
done:
    for (int i = 0; i < 5; i++)
        arg_release(&A[i]);
    return res;
}

static PyMethodDef module_methods[] = {
    {"pose_step", (PyCFunction)(void (*)(void))py_pose_step, METH_FASTCALL, "CommandFilter.peek_pose (servo/kernel.py)"},
    {"ik_solve", (PyCFunction)(void (*)(void))ik_solve, METH_FASTCALL, "the damped-least-squares IK loop (servo/ik.py)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_servo_kernel",
                                    "compiled cycle of the Cartesian stiffness servo", -1, module_methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__servo_kernel(void)
{
    if (PyType_Ready(&KernelType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    if (PyModule_AddIntConstant(m, "ABI", 1) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
