/*
 * supercav_controller_mex.c -- MATLAB / GNU Octave MEX gateway of the generated controller
 * (hand-written template, supercav_casadi; @SCENARIO@).
 *
 * A pure function around the reentrant C API (supercav_controller.h): the controller's
 * state z goes in and comes out, nothing is kept between calls (no persistent or static
 * data), so a call is the same numbers as supercav_controller_step() with the same inputs.
 *
 *   [delta, z_next, status] = supercav_controller_mex(x_meas, t, command, z)
 *   z0   = supercav_controller_mex('z0')     the state of the first call (NZ x 1)
 *   info = supercav_controller_mex('info')   sizes, layout of z, status names
 *
 * x_meas: 12 real doubles (any vector shape), measured state x_E y_E z_E phi psi theta
 * u v w p q r [m, rad, m/s, rad/s]; t: time since the start of the run [s]; command:
 * commanded yaw rate [rad/s]; z: NZ real doubles. Out: delta 6 x 1 [rad], z_next NZ x 1,
 * status (double): 0 converged, 1 not converged, 2 clipped, 3 invalid input, 4 non-finite
 * input, -1 evaluation failed (3, 4, -1: z_next = z and delta the last applied deflections).
 * An argument of the wrong type or size is an error naming it (identifier
 * supercav:controller:<argument>), never a crash.
 */
#include "mex.h"

#include <stdio.h>
#include <string.h>

#include "supercav_controller.h"

/* the blocks of z: name, first and last index (1-based, MATLAB's) */
static const char* const BLOCK_NAMES[] = {@BLOCK_NAMES@};
static const double BLOCK_RANGES[][2] = {@BLOCK_RANGES@};
#define NBLOCKS ((int)(sizeof(BLOCK_NAMES) / sizeof(BLOCK_NAMES[0])))
static const char* const STATUS_NAMES[] = {"evaluation_failed", "converged", "not_converged", "clipped",
                                           "invalid_input", "nonfinite_input"};

/* a real, dense, double array of n elements (any shape), or an error naming it */
static const double* real_doubles(const mxArray* a, const char* name, size_t n) {
  char id[96];
  if (!mxIsDouble(a) || mxIsComplex(a) || mxIsSparse(a)) {
    snprintf(id, sizeof id, "supercav:controller:%s", name);
    mexErrMsgIdAndTxt(id, "%s must be a real double array (full, not complex or sparse)", name);
  }
  if (mxGetNumberOfElements(a) != n) {
    snprintf(id, sizeof id, "supercav:controller:%s", name);
    if (n == 1)
      mexErrMsgIdAndTxt(id, "%s must be a scalar, got %d elements", name, (int)mxGetNumberOfElements(a));
    mexErrMsgIdAndTxt(id, "%s must have %d elements, got %d", name, (int)n, (int)mxGetNumberOfElements(a));
  }
  return mxGetPr(a);
}

static mxArray* column(const double* v, int n) {
  mxArray* a = mxCreateDoubleMatrix((mwSize)n, 1, mxREAL);
  memcpy(mxGetPr(a), v, (size_t)n * sizeof(double));
  return a;
}

static mxArray* info_struct(void) {
  const char* fields[] = {"nx", "nz", "ndelta", "blocks", "status_names", "workspace_bytes", "scenario"};
  mxArray* s = mxCreateStructMatrix(1, 1, 7, fields);
  mxArray* blocks = mxCreateStructMatrix(1, 1, 0, NULL);
  mxArray* names = mxCreateCellMatrix(1, 6);
  int i;
  for (i = 0; i < NBLOCKS; ++i) {
    mxArray* r = mxCreateDoubleMatrix(1, 2, mxREAL);
    mxGetPr(r)[0] = BLOCK_RANGES[i][0];
    mxGetPr(r)[1] = BLOCK_RANGES[i][1];
    mxAddField(blocks, BLOCK_NAMES[i]);
    mxSetField(blocks, 0, BLOCK_NAMES[i], r);
  }
  for (i = 0; i < 6; ++i) mxSetCell(names, i, mxCreateString(STATUS_NAMES[i]));
  mxSetField(s, 0, "nx", mxCreateDoubleScalar(SUPERCAV_CTRL_NX));
  mxSetField(s, 0, "nz", mxCreateDoubleScalar(SUPERCAV_CTRL_NZ));
  mxSetField(s, 0, "ndelta", mxCreateDoubleScalar(SUPERCAV_CTRL_NDELTA));
  mxSetField(s, 0, "blocks", blocks);
  mxSetField(s, 0, "status_names", names);  /* status k is status_names{k + 2} */
  mxSetField(s, 0, "workspace_bytes", mxCreateDoubleScalar((double)supercav_controller_workspace_size()));
  mxSetField(s, 0, "scenario", mxCreateString("@SCENARIO@"));
  return s;
}

void mexFunction(int nlhs, mxArray* plhs[], int nrhs, const mxArray* prhs[]) {
  const double *x, *t, *command, *z;
  double delta[SUPERCAV_CTRL_NDELTA], z_out[SUPERCAV_CTRL_NZ];
  supercav_controller_workspace* ws;
  int status;
  if (nrhs == 1 && mxIsChar(prhs[0])) {
    char query[16];
    if (nlhs > 1) mexErrMsgIdAndTxt("supercav:controller:nargout", "a query has one output");
    if (mxGetString(prhs[0], query, sizeof query) != 0) query[0] = '\0'; /* too long: no query */
    if (strcmp(query, "z0") == 0) {
      plhs[0] = column(SUPERCAV_CTRL_Z0, SUPERCAV_CTRL_NZ);
      return;
    }
    if (strcmp(query, "info") == 0) {
      plhs[0] = info_struct();
      return;
    }
    mexErrMsgIdAndTxt("supercav:controller:query", "the query must be 'z0' or 'info'");
  }
  if (nrhs != 4)
    mexErrMsgIdAndTxt("supercav:controller:nargin",
                      "expected (x_meas, t, command, z) or a query 'z0' / 'info', "
                      "got %d arguments", nrhs);
  if (nlhs > 3)
    mexErrMsgIdAndTxt("supercav:controller:nargout", "at most 3 outputs (delta, z_next, status)");
  x = real_doubles(prhs[0], "x_meas", SUPERCAV_CTRL_NX);
  t = real_doubles(prhs[1], "t", 1);
  command = real_doubles(prhs[2], "command", 1);
  z = real_doubles(prhs[3], "z", SUPERCAV_CTRL_NZ);
  /* the caller's workspace of the C API, freed by MATLAB/Octave on return or on error */
  ws = (supercav_controller_workspace*)mxMalloc(sizeof *ws);
  status = supercav_controller_step(x, *t, *command, z, delta, z_out, ws);
  mxFree(ws);
  plhs[0] = column(delta, SUPERCAV_CTRL_NDELTA);
  if (nlhs > 1) plhs[1] = column(z_out, SUPERCAV_CTRL_NZ);
  if (nlhs > 2) plhs[2] = mxCreateDoubleScalar((double)status);
}
