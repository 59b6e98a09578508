/*
 * supercav_alloc_mex.c -- MATLAB / GNU Octave MEX gateway of the generated control
 * allocator (hand-written template, supercav_casadi).
 *
 * A pure function around the reentrant C solve entry point supercav_alloc_solve_full()
 * (supercav_alloc.h; Yang, Lu & Xu 2023, eqs. 58-59): nothing is kept between calls.
 *
 *   [delta, status, info] = supercav_alloc_mex(x, tau_d, delta_prev)
 *   [delta, status, info] = supercav_alloc_mex(x, tau_d, delta_prev, roll_d)
 *   [delta, status, info] = supercav_alloc_mex(x, tau_d, delta_prev, roll_d, opts)
 *   delta_max = supercav_alloc_mex('delta_max')   the build's deflection limits [rad] (6 x 1)
 *
 * x: 12 real doubles, state x_E y_E z_E phi psi theta u v w p q r (SI, rad); tau_d: 4,
 * desired F_h [N], M_h [N m], F_L [N], M_L [N m]; delta_prev: 6, previous deflections
 * [rad]; roll_d: desired roll moment of the fins [N m] (default 0); opts: a struct with
 * any of delta_max (6, run-time limits [rad]), max_iter (SQP iterations, 0 = the
 * build's), rti (0/1, real-time iteration) and, for a build with free model parameters,
 * theta. Out: delta 6 x 1 [rad], status (double: 0 converged, 1 not converged,
 * 2 clipped, 3 invalid input), info: the solver's diagnostics (supercav_alloc_info).
 * An argument of the wrong type or size, or an unknown opts field, is an error naming it
 * (identifier supercav:alloc:<argument>), never a crash.
 */
#include "mex.h"

#include <stdio.h>
#include <string.h>

#include "supercav_alloc.h"

static void fail(const char* name, const char* what) {
  char id[96];
  /* the identifier is the argument: opts.delta_max -> supercav:alloc:opts (a '.' is no identifier) */
  snprintf(id, sizeof id, "supercav:alloc:%.*s", (int)strcspn(name, "."), name);
  mexErrMsgIdAndTxt(id, "%s %s", name, what);
}

/* a real, dense, double array of n elements (any shape), or an error naming it */
static const double* real_doubles(const mxArray* a, const char* name, size_t n) {
  char msg[96];
  if (!mxIsDouble(a) || mxIsComplex(a) || mxIsSparse(a))
    fail(name, "must be a real double array (full, not complex or sparse)");
  if (mxGetNumberOfElements(a) != n) {
    if (n == 1)
      snprintf(msg, sizeof msg, "must be a scalar, got %d elements", (int)mxGetNumberOfElements(a));
    else
      snprintf(msg, sizeof msg, "must have %d elements, got %d", (int)n, (int)mxGetNumberOfElements(a));
    fail(name, msg);
  }
  return mxGetPr(a);
}

/* a real scalar that is a whole number in [0, hi], as int */
static int whole(const mxArray* a, const char* name, double hi) {
  double v = *real_doubles(a, name, 1);
  char msg[96];
  if (!(v >= 0.0 && v <= hi && v == (double)(int)v)) {
    snprintf(msg, sizeof msg, "must be a whole number in [0, %g]", hi);
    fail(name, msg);
  }
  return (int)v;
}

static mxArray* column(const double* v, int n) {
  mxArray* a = mxCreateDoubleMatrix((mwSize)n, 1, mxREAL);
  memcpy(mxGetPr(a), v, (size_t)n * sizeof(double));
  return a;
}

/* opts: every field known, each checked; theta only in a build that takes it */
static void read_options(const mxArray* s, supercav_alloc_options* opt, const double** theta) {
  int i, n;
  if (!mxIsStruct(s) || mxGetNumberOfElements(s) != 1) fail("opts", "must be a 1 x 1 struct");
  n = mxGetNumberOfFields(s);
  for (i = 0; i < n; ++i) {
    const char* f = mxGetFieldNameByNumber(s, i);
    const mxArray* v = mxGetFieldByNumber(s, 0, i);
    char name[80];
    snprintf(name, sizeof name, "opts.%s", f);
    if (v == NULL) fail(name, "is empty");
    if (strcmp(f, "delta_max") == 0) {
      opt->delta_max = real_doubles(v, "opts.delta_max", SUPERCAV_ALLOC_NDELTA);
    } else if (strcmp(f, "max_iter") == 0) {
      opt->max_iter = whole(v, "opts.max_iter", 1e6);
    } else if (strcmp(f, "rti") == 0) {
      opt->rti = whole(v, "opts.rti", 1);
#ifdef SUPERCAV_ALLOC_NTHETA
    } else if (strcmp(f, "p_free") == 0) {
      *theta = real_doubles(v, "opts.p_free", SUPERCAV_ALLOC_NTHETA);
#endif
    } else {
      fail(name, "is not an option (known: delta_max, max_iter, rti"
#ifdef SUPERCAV_ALLOC_NTHETA
                 ", p_free"
#endif
                 ")");
    }
  }
  (void)theta;
}

static mxArray* info_struct(const supercav_alloc_info* in, supercav_alloc_status s) {
  const char* fields[] = {"tau", "residual", "roll", "stationarity", "objective", "lam_g", "lam_x", "iterations",
                          "qp_iterations", "exact_hessian_steps", "flags", "starts", "evaluations", "status_name"};
  mxArray* a = mxCreateStructMatrix(1, 1, 14, fields);
  mxSetField(a, 0, "tau", column(in->tau, SUPERCAV_ALLOC_NTAU));
  mxSetField(a, 0, "residual", column(in->residual, SUPERCAV_ALLOC_NTAU));
  mxSetField(a, 0, "roll", mxCreateDoubleScalar(in->roll));
  mxSetField(a, 0, "stationarity", mxCreateDoubleScalar(in->stationarity));
  mxSetField(a, 0, "objective", mxCreateDoubleScalar(in->objective));
  mxSetField(a, 0, "lam_g", mxCreateDoubleScalar(in->lam_g));
  mxSetField(a, 0, "lam_x", column(in->lam_x, SUPERCAV_ALLOC_NDELTA));
  mxSetField(a, 0, "iterations", mxCreateDoubleScalar(in->iterations));
  mxSetField(a, 0, "qp_iterations", mxCreateDoubleScalar(in->qp_iterations));
  mxSetField(a, 0, "exact_hessian_steps", mxCreateDoubleScalar(in->exact_hessian_steps));
  mxSetField(a, 0, "flags", mxCreateDoubleScalar(in->flags));
  mxSetField(a, 0, "starts", mxCreateDoubleScalar(in->starts));
  mxSetField(a, 0, "evaluations", mxCreateDoubleScalar(in->evaluations));
  mxSetField(a, 0, "status_name", mxCreateString(supercav_alloc_status_name(s)));
  return a;
}

void mexFunction(int nlhs, mxArray* plhs[], int nrhs, const mxArray* prhs[]) {
  const double *x, *tau_d, *prev, *theta = NULL;
  double roll_d = 0.0, delta[SUPERCAV_ALLOC_NDELTA];
  supercav_alloc_options opt;
  supercav_alloc_info info;
  supercav_alloc_workspace* ws;
  supercav_alloc_status s;
  if (nrhs == 1 && mxIsChar(prhs[0])) {
    char query[16];
    if (mxGetString(prhs[0], query, sizeof query) != 0 || strcmp(query, "delta_max") != 0)
      fail("query", "must be 'delta_max'");
    plhs[0] = column(SUPERCAV_ALLOC_DELTA_MAX, SUPERCAV_ALLOC_NDELTA);
    return;
  }
  if (nrhs < 3 || nrhs > 5)
    mexErrMsgIdAndTxt("supercav:alloc:nargin", "expected (x, tau_d, delta_prev[, roll_d[, opts]]) "
                      "or the query 'delta_max', got %d arguments", nrhs);
  if (nlhs > 3) mexErrMsgIdAndTxt("supercav:alloc:nargout", "at most 3 outputs (delta, status, info)");
  x = real_doubles(prhs[0], "x", SUPERCAV_ALLOC_NX);
  tau_d = real_doubles(prhs[1], "tau_d", SUPERCAV_ALLOC_NTAU);
  prev = real_doubles(prhs[2], "delta_prev", SUPERCAV_ALLOC_NDELTA);
  if (nrhs > 3) roll_d = *real_doubles(prhs[3], "roll_d", 1);
  memset(&opt, 0, sizeof opt);  /* NULL limits, the build's iteration bound, converged mode */
  if (nrhs > 4) read_options(prhs[4], &opt, &theta);
  ws = (supercav_alloc_workspace*)mxMalloc(sizeof *ws);  /* freed by MATLAB/Octave on error too */
  s = supercav_alloc_solve_full(x, tau_d, roll_d, prev, theta, &opt, delta, &info, ws);
  mxFree(ws);
  plhs[0] = column(delta, SUPERCAV_ALLOC_NDELTA);
  if (nlhs > 1) plhs[1] = mxCreateDoubleScalar((double)s);
  if (nlhs > 2) plhs[2] = info_struct(&info, s);
}
