/* m7_main.c -- minimal bare-metal program for a Cortex-M7 build: one call of
 * the allocator on one shipped case.  Only there to link the allocator into
 * an executable (newlib-nano) so that its size, its stack depth and the
 * absence of malloc/free/stdio can be shown; no I/O. */
#include "alloc_cases.h"
#include "supercav_alloc.h"

static supercav_alloc_workspace ws; /* the program's, not the allocator's */
volatile double m7_result[SUPERCAV_ALLOC_NDELTA];
volatile int m7_status;

int main(void) {
  double delta[SUPERCAV_ALLOC_NDELTA];
  supercav_alloc_info info;
  int i;
  m7_status = (int)supercav_alloc_solve(alloc_x[0], alloc_tau[0], alloc_prev[0], delta, &info, &ws);
  for (i = 0; i < SUPERCAV_ALLOC_NDELTA; ++i) m7_result[i] = delta[i];
  for (;;) {
  }
  return 0;
}
