/* supercav_controller.c -- C API of the generated controller (hand-written template). */
#include "supercav_controller.h"
#include "supercav_alloc.h"
#include "supercav_ctrl_gen.h"

#include <math.h>

const int SUPERCAV_CTRL_NZ_VALUE = SUPERCAV_CTRL_NZ;
const double SUPERCAV_CTRL_Z0[SUPERCAV_CTRL_NZ] = {@Z0@};

unsigned long supercav_controller_workspace_size(void) {
  return (unsigned long)sizeof(supercav_controller_workspace);
}

static int all_finite(const double* v, int n) {
  int i;
  for (i = 0; i < n; ++i) {
    if (!isfinite(v[i])) return 0;
  }
  return 1;
}

/* A rejected sample: the state is passed through bit for bit and the last applied
 * deflections are held (clipped to the limits, 0 where not finite: only a corrupt
 * z_in can hold such values; from a valid state the clip changes nothing). */
static int reject(const double* z_in, double* delta, double* z_out, int status) {
  int i;
  for (i = 0; i < SUPERCAV_CTRL_NZ; ++i) z_out[i] = z_in[i];
  for (i = 0; i < SUPERCAV_CTRL_NDELTA; ++i) {
    double v = z_in[SUPERCAV_CTRL_APPLIED + i], lim = SUPERCAV_ALLOC_DELTA_MAX[i];
    delta[i] = !isfinite(v) ? 0.0 : (v > lim ? lim : (v < -lim ? -lim : v));
  }
  return status;
}

int supercav_controller_step(const double x_meas[SUPERCAV_CTRL_NX], double t, double command,
                             const double z_in[SUPERCAV_CTRL_NZ], double delta[SUPERCAV_CTRL_NDELTA],
                             double z_out[SUPERCAV_CTRL_NZ], supercav_controller_workspace* ws) {
  double s;
  /* every input is checked before anything is written: a NaN would otherwise
   * reach the adaptive laws and stay in the state for every later call */
  if (!all_finite(x_meas, SUPERCAV_CTRL_NX) || !isfinite(t) || !isfinite(command) ||
      !all_finite(z_in, SUPERCAV_CTRL_NZ))
    return reject(z_in, delta, z_out, SUPERCAV_CTRL_NONFINITE_INPUT);
  ws->arg[0] = x_meas;
  ws->arg[1] = &t;
  ws->arg[2] = &command;
  ws->arg[3] = z_in;
  ws->res[0] = delta;
  ws->res[1] = z_out;
  ws->res[2] = &ws->status;
  if (supercav_ctrl_step(ws->arg, ws->res, ws->iw, ws->w, 0) != 0) return reject(z_in, delta, z_out, -1);
  s = ws->status;
  if (!(s >= 0.0 && s <= 3.0)) return reject(z_in, delta, z_out, -1);
  /* finite inputs outside the model's range (u = 0, 1e300 m/s): what the laws made
   * of them is not kept either */
  if (s == 3.0 || !all_finite(z_out, SUPERCAV_CTRL_NZ) || !all_finite(delta, SUPERCAV_CTRL_NDELTA))
    return reject(z_in, delta, z_out, SUPERCAV_CTRL_INVALID_INPUT);
  return (int)s;
}
