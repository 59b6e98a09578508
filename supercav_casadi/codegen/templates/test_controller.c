/* test_controller.c -- replays a recorded fast-path closed-loop run through the generated
 * controller: every step's deflections must equal the loop's (within 1e-12 rad; the steps
 * that differ at all are counted); times the calls. Prints one JSON line; exit code 1 on a
 * difference.
 *   ./test_controller [repeats]       replay and timing
 *   ./test_controller --dump          each step's status and deflections, then the final state (%a)
 *   ./test_controller --compare A B   two dumps agree bit for bit */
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

/* the replay, every step's status and deflections and the final state in hex (exact) */
static int dump(void) {
  int k, i, cur = 0;
  double delta[SUPERCAV_CTRL_NDELTA];
  memcpy(z[0], SUPERCAV_CTRL_Z0, sizeof z[0]);
  for (k = 0; k < CTRL_NSTEPS; ++k) {
    int s = supercav_controller_step(ctrl_x[k], ctrl_t[k], ctrl_command, z[cur], delta, z[1 - cur], &ws);
    cur = 1 - cur;
    printf("%d %d", k, s);
    for (i = 0; i < SUPERCAV_CTRL_NDELTA; ++i) printf(" %a", delta[i]);
    printf("\n");
  }
  printf("%d z", CTRL_NSTEPS);
  for (i = 0; i < SUPERCAV_CTRL_NZ; ++i) printf(" %a", z[cur][i]);
  printf("\n");
  return 0;
}

/* two dumps: the steps whose status or deflections differ in any bit, the first of them,
 * the largest deflection difference, and whether the final states are the same bits */
static int compare(const char* fa, const char* fb) {
  FILE* a = fopen(fa, "r");
  FILE* b = fopen(fb, "r");
  int k, i, bits = 0, first = -1, z_equal = 1;
  double max_diff = 0.0;
  if (!a || !b) return 2;
  for (k = 0; k < CTRL_NSTEPS; ++k) {
    int ka, sa, kb, sb, differ = 0;
    double da, db;
    if (fscanf(a, "%d %d", &ka, &sa) != 2 || fscanf(b, "%d %d", &kb, &sb) != 2) return 2;
    for (i = 0; i < SUPERCAV_CTRL_NDELTA; ++i) {
      if (fscanf(a, "%la", &da) != 1 || fscanf(b, "%la", &db) != 1) return 2;
      if (fabs(da - db) > max_diff) max_diff = fabs(da - db);
      if (memcmp(&da, &db, sizeof da) != 0) differ = 1;
    }
    if (ka != kb || sa != sb) differ = 1;
    if (differ) {
      ++bits;
      if (first < 0) first = k;
    }
  }
  if (fscanf(a, "%*d z") != 0 || fscanf(b, "%*d z") != 0) return 2;
  for (i = 0; i < SUPERCAV_CTRL_NZ; ++i) {
    double va, vb;
    if (fscanf(a, "%la", &va) != 1 || fscanf(b, "%la", &vb) != 1) return 2;
    if (memcmp(&va, &vb, sizeof va) != 0) z_equal = 0;
  }
  fclose(a);
  fclose(b);
  printf("{\"compared\": %d, \"bit_differences\": %d, \"first_difference_step\": %d, \"max_delta_diff_rad\": %.3e, "
         "\"final_state_equal\": %s}\n", CTRL_NSTEPS, bits, first, max_diff, z_equal ? "true" : "false");
  return (bits == 0 && z_equal) ? 0 : 1;
}

int main(int argc, char** argv) {
  int repeats, r, k, i, bad_status = 0, cur, differing = 0;
  double max_diff = 0.0, delta[SUPERCAV_CTRL_NDELTA], *times;
  if (argc > 1 && strcmp(argv[1], "--dump") == 0) return dump();
  if (argc > 3 && strcmp(argv[1], "--compare") == 0) return compare(argv[2], argv[3]);
  repeats = argc > 1 ? atoi(argv[1]) : 5;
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
      if (r == 0 && memcmp(delta, ctrl_delta[k], sizeof delta) != 0) ++differing;
    }
  }
  qsort(times, (size_t)(repeats * CTRL_NSTEPS), sizeof(double), cmp);
  printf("{\"steps\": %d, \"repeats\": %d, \"max_delta_diff_rad\": %.3e, \"differing_steps\": %d, \"bad_status\": %d, "
         "\"median_us\": %.3f, \"p99_us\": %.3f, \"p999_us\": %.3f, \"max_us\": %.3f, \"workspace_bytes\": %lu}\n",
         CTRL_NSTEPS, repeats, max_diff, differing, bad_status, times[repeats * CTRL_NSTEPS / 2],
         times[(int)(0.99 * (repeats * CTRL_NSTEPS - 1))], times[(int)(0.999 * (repeats * CTRL_NSTEPS - 1))],
         times[repeats * CTRL_NSTEPS - 1], supercav_controller_workspace_size());
  free(times);
  return (max_diff <= 1e-12 && bad_status == 0) ? 0 : 1;
}
