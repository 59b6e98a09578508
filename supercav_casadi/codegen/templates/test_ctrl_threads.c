/* test_ctrl_threads.c -- reentrancy of the generated controller: two threads, each with its
 * own workspace and state, replay the recorded run (thread 1 with the command scaled, so the
 * inputs differ), 10^4 calls each by default (the run restarted from SUPERCAV_CTRL_Z0 when it
 * ends); every output must equal, bit for bit, the single-thread result. Prints one JSON
 * line; exit code 1 on any difference. */
#define _POSIX_C_SOURCE 200112L
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ctrl_cases.h"
#include "supercav_controller.h"

typedef struct {
  int kind, calls;
  double* out; /* calls x (6 deflections + status) */
  double z[2][SUPERCAV_CTRL_NZ];
  supercav_controller_workspace ws;
} job;

static void* run(void* arg) {
  job* j = (job*)arg;
  int k, i, cur = 0;
  double delta[SUPERCAV_CTRL_NDELTA];
  double command = j->kind ? 0.5 * ctrl_command : ctrl_command;
  for (k = 0; k < j->calls; ++k) {
    int c = k % CTRL_NSTEPS, s;
    if (c == 0) {
      memcpy(j->z[0], SUPERCAV_CTRL_Z0, sizeof j->z[0]);
      cur = 0;
    }
    s = supercav_controller_step(ctrl_x[c], ctrl_t[c], command, j->z[cur], delta, j->z[1 - cur], &j->ws);
    cur = 1 - cur;
    for (i = 0; i < SUPERCAV_CTRL_NDELTA; ++i) j->out[k * 7 + i] = delta[i];
    j->out[k * 7 + 6] = (double)s;
  }
  return 0;
}

int main(int argc, char** argv) {
  int calls = argc > 1 ? atoi(argv[1]) : 10000, t, k, diff = 0;
  static job single[2], multi[2];
  pthread_t th[2];
  for (t = 0; t < 2; ++t) {
    single[t].kind = multi[t].kind = t;
    single[t].calls = multi[t].calls = calls;
    single[t].out = (double*)malloc(sizeof(double) * 7 * (size_t)calls);
    multi[t].out = (double*)malloc(sizeof(double) * 7 * (size_t)calls);
    if (!single[t].out || !multi[t].out) return 2;
    run(&single[t]);
  }
  for (t = 0; t < 2; ++t) pthread_create(&th[t], 0, run, &multi[t]);
  for (t = 0; t < 2; ++t) pthread_join(th[t], 0);
  for (t = 0; t < 2; ++t) {
    for (k = 0; k < 7 * calls; ++k) diff += memcmp(&single[t].out[k], &multi[t].out[k], sizeof(double)) != 0;
  }
  printf("{\"threads\": 2, \"calls_per_thread\": %d, \"differences\": %d}\n", calls, diff);
  for (t = 0; t < 2; ++t) {
    free(single[t].out);
    free(multi[t].out);
  }
  return diff ? 1 : 0;
}
