/* supercav_controller.c -- C API of the generated controller (hand-written template). */
#include "supercav_controller.h"
#include "supercav_ctrl_gen.h"

#include <math.h>

const int SUPERCAV_CTRL_NZ_VALUE = SUPERCAV_CTRL_NZ;
const double SUPERCAV_CTRL_Z0[SUPERCAV_CTRL_NZ] = {@Z0@};

unsigned long supercav_controller_workspace_size(void) {
  return (unsigned long)sizeof(supercav_controller_workspace);
}

int supercav_controller_step(const double x_meas[SUPERCAV_CTRL_NX], double t, double command,
                             const double z_in[SUPERCAV_CTRL_NZ], double delta[SUPERCAV_CTRL_NDELTA],
                             double z_out[SUPERCAV_CTRL_NZ], supercav_controller_workspace* ws) {
  double s;
  ws->arg[0] = x_meas;
  ws->arg[1] = &t;
  ws->arg[2] = &command;
  ws->arg[3] = z_in;
  ws->res[0] = delta;
  ws->res[1] = z_out;
  ws->res[2] = &ws->status;
  if (supercav_ctrl_step(ws->arg, ws->res, ws->iw, ws->w, 0) != 0) return -1;
  s = ws->status;
  if (!(s >= 0.0 && s <= 3.0)) return -1;
  return (int)s;
}
