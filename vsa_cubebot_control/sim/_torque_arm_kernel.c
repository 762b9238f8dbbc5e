/* Compiled physics step of TorqueArmSim (sim/torque_arm.py, `_step_fast`): the 1 kHz loop's plant,
 * a FrictionModel with stiction and no pedestal clamp.
 *
 * Pinocchio's computeAllTerms is called from Python before; this reads data.M (upper triangle)
 * and data.nle and does the rest in one call: A = M + dt D, the explicit friction (viscous,
 * Coulomb + Stribeck for sliding joints), the Karnopp stick-slip solve (free joints solved with
 * the stuck ones held, breakaway of the joint whose needed friction exceeds its level most, up to
 * n + 1 rounds), sticking of sliding joints whose velocity reverses, and the semi-implicit update.
 * The same numbers as the Python step to 1e-12 (test/test_sim_fast_step.py). A is symmetric
 * positive definite (inertia + positive damping), so the free block is solved by Cholesky; a
 * failed factorisation raises ValueError and the caller uses the Python step. SI units.
 * Build: setup.py (optional extension). No -ffast-math (IEEE comparisons and signs matter).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define NMAX 7

static int get(PyObject *obj, Py_buffer *view, int writable, char code, int rows, int cols, const char *name)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_STRIDES | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    const char *f = view->format ? view->format : "B";
    if (*f == '<' || *f == '=' || *f == '@')
        f++;
    int ndim = cols ? 2 : 1;
    if (f[0] != code || f[1] != 0 || view->ndim != ndim || view->shape[0] != rows || (cols && view->shape[1] != cols)) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "%s: expected a %s array of shape (%d%s)", name,
                     code == 'd' ? "float64" : "bool", rows, cols ? ", n" : "");
        return -1;
    }
    return 0;
}

#define D1(v, i) (*(double *)((char *)(v).buf + (i) * (v).strides[0]))
#define D2(v, i, j) (*(double *)((char *)(v).buf + (i) * (v).strides[0] + (j) * (v).strides[1]))
#define B1(v, i) (*(char *)((char *)(v).buf + (i) * (v).strides[0]))

static double sign(double x)
{
    return x > 0 ? 1.0 : x < 0 ? -1.0 : 0.0;
}

/* Solve A[f, f] x = b for the free joints (mask), Cholesky; 0 on success. */
static int solve_free(const double *A, const int *free, int n, const double *b, double *x)
{
    int idx[NMAX], m = 0;
    for (int i = 0; i < n; i++)
        if (free[i])
            idx[m++] = i;
    double L[NMAX * NMAX], y[NMAX];
    for (int j = 0; j < m; j++) {
        double d = A[idx[j] * n + idx[j]];
        for (int k = 0; k < j; k++)
            d -= L[j * m + k] * L[j * m + k];
        if (!(d > 0.0))
            return -1;
        d = sqrt(d);
        L[j * m + j] = d;
        for (int i = j + 1; i < m; i++) {
            double s = A[idx[i] * n + idx[j]];
            for (int k = 0; k < j; k++)
                s -= L[i * m + k] * L[j * m + k];
            L[i * m + j] = s / d;
        }
    }
    for (int i = 0; i < m; i++) {
        double s = b[idx[i]];
        for (int k = 0; k < i; k++)
            s -= L[i * m + k] * y[k];
        y[i] = s / L[i * m + i];
    }
    for (int i = m - 1; i >= 0; i--) {
        double s = y[i];
        for (int k = i + 1; k < m; k++)
            s -= L[k * m + i] * y[k];
        y[i] = s / L[i * m + i];
    }
    for (int i = 0; i < m; i++)
        x[idx[i]] = y[i];
    return 0;
}

/* step(M, nle, q, v, tau, offset, viscous, coulomb, stiction, stribeck_velocity, dt, stuck, slide_dir,
 *      friction_torque, q_out, v_out): stuck (bool), slide_dir, friction_torque updated in place. */
static PyObject *step(PyObject *module, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 16) {
        PyErr_SetString(PyExc_TypeError, "step() takes 16 arguments");
        return NULL;
    }
    double vs = PyFloat_AsDouble(args[9]), dt = PyFloat_AsDouble(args[10]);
    if (PyErr_Occurred())
        return NULL;
    Py_buffer b[16];
    int got = 0, n = 0;
    PyObject *result = NULL;
    Py_buffer probe;                                  /* the joint count from q */
    if (PyObject_GetBuffer(args[2], &probe, PyBUF_STRIDES | PyBUF_FORMAT) < 0)
        return NULL;
    n = probe.ndim == 1 ? (int)probe.shape[0] : -1;
    PyBuffer_Release(&probe);
    if (n < 1 || n > NMAX) {
        PyErr_SetString(PyExc_ValueError, "step: q must be a float64 vector of 1..7 joints");
        return NULL;
    }
    static const char *names[16] = {"M", "nle", "q", "v", "tau", "offset", "viscous", "coulomb", "stiction", "", "",
                                    "stuck", "slide_dir", "friction_torque", "q_out", "v_out"};
    for (got = 0; got < 16; got++) {
        if (got == 9 || got == 10)
            continue;
        int writable = got >= 11, cols = got == 0 ? n : 0;
        char code = got == 11 ? '?' : 'd';
        if (get(args[got], &b[got], writable, code, n, cols, names[got]) < 0)
            goto done;
    }
    {
        double A[NMAX * NMAX], q[NMAX], v[NMAX], rhs[NMAX], fex[NMAX], dv[NMAX], s[NMAX], slide[NMAX];
        int stuck[NMAX];
        for (int i = 0; i < n; i++) {
            for (int j = i; j < n; j++)
                A[i * n + j] = A[j * n + i] = D2(b[0], i, j);      /* CRBA fills the upper triangle */
            A[i * n + i] += dt * D1(b[6], i);
            q[i] = D1(b[2], i);
            v[i] = D1(b[3], i);
            s[i] = D1(b[8], i);
            stuck[i] = B1(b[11], i) != 0;
            slide[i] = D1(b[12], i);
        }
        double vstr = vs;
        for (int i = 0; i < n; i++) {
            double bi = D1(b[6], i), ci = D1(b[7], i), vi = v[i];
            double f = -(bi * vi);
            if (!stuck[i]) {
                double level = ci + (s[i] - ci) * exp(-pow(vi / vstr, 2));
                f -= level * (vi != 0 ? sign(vi) : slide[i]);
            }
            fex[i] = f;
            rhs[i] = ((D1(b[4], i) + D1(b[5], i)) - D1(b[1], i) + f) * dt;
        }
        double ftorque[NMAX];
        memcpy(ftorque, fex, sizeof(double) * n);
        /* stick-slip solve (TorqueArmSim._solve_stick_slip) */
        for (int round = 0; round <= n; round++) {
            int any_free = 0, any_stuck = 0, free[NMAX];
            double r[NMAX];
            for (int i = 0; i < n; i++) {
                free[i] = !stuck[i];
                any_free |= free[i];
                any_stuck |= stuck[i];
                dv[i] = stuck[i] ? -v[i] : 0.0;
            }
            if (any_free) {
                for (int i = 0; i < n; i++) {
                    if (!free[i])
                        continue;
                    double x = rhs[i];
                    for (int j = 0; j < n; j++)
                        if (stuck[j])
                            x -= A[i * n + j] * dv[j];
                    r[i] = x;
                }
                double sol[NMAX];
                if (solve_free(A, free, n, r, sol)) {
                    PyErr_SetString(PyExc_ValueError, "step: M + dt D is not positive definite");
                    goto done;
                }
                for (int i = 0; i < n; i++)
                    if (free[i])
                        dv[i] = sol[i];
            }
            if (!any_stuck)
                break;
            int worst = -1;
            double worst_ratio = -1.0, worst_need = 0.0, need[NMAX];
            for (int i = 0; i < n; i++) {
                if (!stuck[i])
                    continue;
                double x = 0.0;
                for (int j = 0; j < n; j++)
                    x += A[i * n + j] * dv[j];
                need[i] = (x - rhs[i]) / dt;
                double ratio = fabs(need[i]) / s[i];
                if (ratio > worst_ratio) {
                    worst_ratio = ratio;
                    worst = i;
                    worst_need = need[i];
                }
            }
            if (worst_ratio <= 1.0) {
                for (int i = 0; i < n; i++)
                    if (stuck[i])
                        ftorque[i] = need[i];
                break;
            }
            stuck[worst] = 0;                                   /* breakaway */
            slide[worst] = -sign(worst_need);                   /* slides along the net drive */
            rhs[worst] += dt * (-s[worst] * slide[worst]);
        }
        /* a sliding joint sticks when its velocity reverses (or reaches zero) */
        for (int i = 0; i < n; i++) {
            double vn = v[i] + dv[i];
            if (!stuck[i] && s[i] > 0 && vn * (v[i] != 0 ? v[i] : slide[i]) <= 0) {
                vn = 0.0;
                stuck[i] = 1;
            }
            if (!stuck[i])
                slide[i] = sign(vn);
            D1(b[15], i) = vn;
            D1(b[14], i) = q[i] + dt * vn;
            B1(b[11], i) = (char)stuck[i];
            D1(b[12], i) = slide[i];
            D1(b[13], i) = ftorque[i];
        }
        result = Py_None;
        Py_INCREF(result);
    }
done:
    for (int i = 0; i < got; i++)
        if (i != 9 && i != 10)
            PyBuffer_Release(&b[i]);
    return result;
}

static PyMethodDef methods[] = {
    {"step", (PyCFunction)(void (*)(void))step, METH_FASTCALL, "one physics step (see sim/torque_arm.py)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_torque_arm_kernel",
                                    "compiled physics step of the simulated torque-controlled arm", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__torque_arm_kernel(void)
{
    return PyModule_Create(&module);
}
