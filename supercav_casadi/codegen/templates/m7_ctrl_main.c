/* m7_ctrl_main.c -- minimal bare-metal program for a Cortex-M7 build of the generated
 * controller: one control step on the first recorded sample.  Only there to link the
 * controller into an executable (newlib-nano) so that its size, its stack depth and the
 * absence of malloc/free/stdio can be shown; no I/O.  The recorded samples it reads
 * (ctrl_x, ctrl_t) are linked with it: test data, not controller (docs/allocation.md). */
#include "ctrl_cases.h"
#include "supercav_controller.h"

static supercav_controller_workspace ws; /* the program's, not the controller's */
static double z_next[SUPERCAV_CTRL_NZ];
volatile double m7_result[SUPERCAV_CTRL_NDELTA];
volatile int m7_status;

int main(void) {
  double delta[SUPERCAV_CTRL_NDELTA];
  int i;
  m7_status = supercav_controller_step(ctrl_x[0], ctrl_t[0], ctrl_command, SUPERCAV_CTRL_Z0, delta, z_next, &ws);
  for (i = 0; i < SUPERCAV_CTRL_NDELTA; ++i) m7_result[i] = delta[i];
  for (;;) {
  }
  return 0;
}
