/* test_threads.c -- reentrancy: two threads, each with its own workspace, call
 * the allocator on different inputs (10^4 calls each by default) at the same
 * time; every result must equal, bit for bit, the single-thread result.
 * Prints one JSON line; exit code 1 on any difference. */
#define _POSIX_C_SOURCE 200112L
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "alloc_cases.h"
#include "supercav_alloc.h"

typedef struct {
  int kind;      /* 0: the reachable cases, 1: the same states with targets beyond reach */
  int calls;
  double* out;   /* calls x (6 deflections + status + iterations) */
  supercav_alloc_workspace ws;
} job;

static void inputs(int kind, int k, double tau[SUPERCAV_ALLOC_NTAU]) {
  int i, c = k % ALLOC_NCASES;
  for (i = 0; i < SUPERCAV_ALLOC_NTAU; ++i) {
    tau[i] = alloc_tau[c][i];
    if (kind == 1) tau[i] = ((c + i) % 2 ? 1.0 : -1.0) * (2.0 + (k % 7)) * SUPERCAV_ALLOC_SCALE[i];
  }
}

static void* run(void* arg) {
  job* j = (job*)arg;
  int k, i;
  double tau[SUPERCAV_ALLOC_NTAU], delta[SUPERCAV_ALLOC_NDELTA];
  supercav_alloc_info info;
  for (k = 0; k < j->calls; ++k) {
    supercav_alloc_status s;
    inputs(j->kind, k, tau);
    s = supercav_alloc_solve(alloc_x[k % ALLOC_NCASES], tau, alloc_prev[k % ALLOC_NCASES], delta, &info, &j->ws);
    for (i = 0; i < SUPERCAV_ALLOC_NDELTA; ++i) j->out[k * 8 + i] = delta[i];
    j->out[k * 8 + 6] = (double)s;
    j->out[k * 8 + 7] = (double)info.iterations;
  }
  return NULL;
}

int main(int argc, char** argv) {
  int calls = argc > 1 ? atoi(argv[1]) : 10000;
  int t, diff[2] = {0, 0};
  job* jobs[2];
  double* ref[2];
  pthread_t th[2];
  for (t = 0; t < 2; ++t) {
    jobs[t] = (job*)calloc(1, sizeof(job));
    ref[t] = (double*)calloc((size_t)calls * 8, sizeof(double));
    if (!jobs[t] || !ref[t]) return 2;
    jobs[t]->kind = t;
    jobs[t]->calls = calls;
    jobs[t]->out = (double*)calloc((size_t)calls * 8, sizeof(double));
    if (!jobs[t]->out) return 2;
    /* single-thread reference */
    run(jobs[t]);
    memcpy(ref[t], jobs[t]->out, sizeof(double) * (size_t)calls * 8);
    memset(jobs[t]->out, 0, sizeof(double) * (size_t)calls * 8);
  }
  for (t = 0; t < 2; ++t) {
    if (pthread_create(&th[t], NULL, run, jobs[t]) != 0) return 2;
  }
  for (t = 0; t < 2; ++t) pthread_join(th[t], NULL);
  for (t = 0; t < 2; ++t) {
    int k;
    for (k = 0; k < calls; ++k) {
      if (memcmp(&ref[t][k * 8], &jobs[t]->out[k * 8], 8 * sizeof(double)) != 0) ++diff[t];
    }
  }
  printf("{\"calls_per_thread\": %d, \"differ_reachable\": %d, \"differ_unreachable\": %d}\n", calls, diff[0],
         diff[1]);
  for (t = 0; t < 2; ++t) {
    free(jobs[t]->out);
    free(jobs[t]);
    free(ref[t]);
  }
  return diff[0] + diff[1] ? 1 : 0;
}
