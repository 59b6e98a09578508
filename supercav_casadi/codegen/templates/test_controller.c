/* test_controller.c -- replays a recorded fast-path closed-loop run through the generated
 * controller: every step's deflections must equal the loop's (within 1e-12 rad); times the
 * calls. Prints one JSON line; exit code 1 on a difference.  ./test_controller [repeats] */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "ctrl_cases.h"
#include "supercav_controller.h"

static double now_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

static int cmp(const void* a, const void* b) {
  double x = *(const double*)a, y = *(const double*)b;
  return (x > y) - (x < y);
}

static supercav_controller_workspace ws;
static double z[2][SUPERCAV_CTRL_NZ];

int main(int argc, char** argv) {
  int repeats = argc > 1 ? atoi(argv[1]) : 5, r, k, i, bad_status = 0, cur;
  double max_diff = 0.0, delta[SUPERCAV_CTRL_NDELTA], *times;
  if (repeats < 1) repeats = 1;
  times = (double*)malloc(sizeof(double) * (size_t)(repeats * CTRL_NSTEPS));
  if (!times) return 2;
  for (r = 0; r < repeats; ++r) {
    memcpy(z[0], SUPERCAV_CTRL_Z0, sizeof z[0]);
    cur = 0;
    for (k = 0; k < CTRL_NSTEPS; ++k) {
      double t0 = now_us();
      int s = supercav_controller_step(ctrl_x[k], ctrl_t[k], ctrl_command, z[cur], delta, z[1 - cur], &ws);
      times[r * CTRL_NSTEPS + k] = now_us() - t0;
      cur = 1 - cur;
      if (s < 0 || s >= 3) ++bad_status; /* a rejected sample */
      for (i = 0; i < SUPERCAV_CTRL_NDELTA; ++i) {
        double e = fabs(delta[i] - ctrl_delta[k][i]);
        if (!(e <= max_diff)) max_diff = e;
      }
    }
  }
  qsort(times, (size_t)(repeats * CTRL_NSTEPS), sizeof(double), cmp);
  printf("{\"steps\": %d, \"repeats\": %d, \"max_delta_diff_rad\": %.3e, \"bad_status\": %d, "
         "\"median_us\": %.3f, \"p99_us\": %.3f, \"p999_us\": %.3f, \"max_us\": %.3f, \"workspace_bytes\": %lu}\n",
         CTRL_NSTEPS, repeats, max_diff, bad_status, times[repeats * CTRL_NSTEPS / 2],
         times[(int)(0.99 * (repeats * CTRL_NSTEPS - 1))], times[(int)(0.999 * (repeats * CTRL_NSTEPS - 1))],
         times[repeats * CTRL_NSTEPS - 1], supercav_controller_workspace_size());
  free(times);
  return (max_diff <= 1e-12 && bad_status == 0) ? 0 : 1;
}
