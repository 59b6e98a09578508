/* search_alloc.c -- a seeded adversarial random search for the allocator's worst case.
 * Prints one JSON line; exit code 1 if any result breaks a guarantee (deflections out of
 * bounds, a good status with the roll equality beyond SUPERCAV_ALLOC_ROLL_TOL, more work
 * than the coded bounds).
 *
 *   ./search_alloc [inputs] [seed] [repeats]
 *
 * Each input is a shipped reachable case with 1 to 3 of its 23 input positions (x, tau_d,
 * delta_prev, roll_d) set to +-10^e, e uniform in [-3, 12] (70 %) or [-3, 300], solved in
 * the converged mode (70 %) or the real-time mode (30 %). Its time is the fastest of
 * `repeats` calls, in CPU time of the thread: the input's cost without preemption. */
#define _POSIX_C_SOURCE 200112L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "alloc_cases.h"
#include "supercav_alloc.h"

/* CPU time of this thread: the input's own cost, not the time other jobs held the CPU */
static double now_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

/* splitmix64: a seeded, platform-independent stream */
static unsigned long long next(unsigned long long* s) {
  unsigned long long z = (*s += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

static double uniform(unsigned long long* s) { return (double)(next(s) >> 11) * (1.0 / 9007199254740992.0); }

static supercav_alloc_workspace ws;

/* per start: the budget, plus what one SQP iteration may add after its last check (a
 * second-order correction, the new iterate's Jacobian, a Hessian) and the final
 * projection (4): see solve_from in supercav_alloc.c */
#define EVAL_BOUND (2 * (SUPERCAV_ALLOC_EVAL_BUDGET + 8))

int main(int argc, char** argv) {
  long n = argc > 1 ? atol(argv[1]) : 10000, k;
  unsigned long long seed = argc > 2 ? strtoull(argv[2], 0, 10) : 0ULL, s = seed;
  int repeats = argc > 3 ? atoi(argv[3]) : 3, r, i, j, it_max = 0, qp_max = 0, status_n[4] = {0, 0, 0, 0};
  int bad_bounds = 0, bad_roll = 0, bad_status = 0, over_work = 0, worst_rti = 0, ev_max = 0;
  double worst_us = 0.0, worst_roll_good = 0.0, total_us = 0.0;
  double wx[SUPERCAV_ALLOC_NX], wt[SUPERCAV_ALLOC_NTAU], wp[SUPERCAV_ALLOC_NDELTA], wr = 0.0;
  supercav_alloc_options rti = {0, 0, 1};
  if (repeats < 1) repeats = 1;
  memset(wx, 0, sizeof wx);
  memset(wt, 0, sizeof wt);
  memset(wp, 0, sizeof wp);
  for (k = 0; k < n; ++k) {
    double x[SUPERCAV_ALLOC_NX], tau[SUPERCAV_ALLOC_NTAU], prev[SUPERCAV_ALLOC_NDELTA], roll_d = 0.0, best = 0.0;
    double delta[SUPERCAV_ALLOC_NDELTA], err;
    int c = (int)(next(&s) % ALLOC_NCASES), m = 1 + (int)(next(&s) % 3), use_rti;
    supercav_alloc_info info;
    supercav_alloc_status st = SUPERCAV_ALLOC_INVALID_INPUT;
    memcpy(x, alloc_x[c], sizeof x);
    memcpy(tau, alloc_tau[c], sizeof tau);
    memcpy(prev, alloc_prev[c], sizeof prev);
    for (j = 0; j < m; ++j) {
      int w = (int)(next(&s) % 23);
      double e = -3.0 + uniform(&s) * (uniform(&s) < 0.3 ? 303.0 : 15.0);
      double v = (next(&s) & 1 ? 1.0 : -1.0) * pow(10.0, e);
      if (w < 12) x[w] = v;
      else if (w < 16) tau[w - 12] = v;
      else if (w < 22) prev[w - 16] = v;
      else roll_d = v;
    }
    use_rti = uniform(&s) < 0.3;
    for (r = 0; r < repeats; ++r) {
      double t0 = now_us(), dt;
      st = supercav_alloc_solve_opt(x, tau, roll_d, prev, use_rti ? &rti : 0, delta, &info, &ws);
      dt = now_us() - t0;
      if (r == 0 || dt < best) best = dt;
    }
    total_us += best;
    if ((int)st < 0 || (int)st > 3) { ++bad_status; continue; }
    ++status_n[st];
    for (i = 0; i < SUPERCAV_ALLOC_NDELTA; ++i) {
      if (!(fabs(delta[i]) <= SUPERCAV_ALLOC_DELTA_MAX[i])) { ++bad_bounds; break; }
    }
    if (st == SUPERCAV_ALLOC_CONVERGED || st == SUPERCAV_ALLOC_CLIPPED) {
      err = fabs(info.roll - roll_d) / SUPERCAV_ALLOC_SCALE[1];
      if (!(err <= SUPERCAV_ALLOC_ROLL_TOL)) ++bad_roll;
      if (err > worst_roll_good) worst_roll_good = err;
    }
    if (info.iterations > 2 * SUPERCAV_ALLOC_MAX_ITER || info.qp_iterations > 2 * SUPERCAV_ALLOC_QP_BUDGET ||
        info.evaluations > EVAL_BOUND)
      ++over_work;
    if (info.evaluations > ev_max) ev_max = info.evaluations;
    if (info.iterations > it_max) it_max = info.iterations;
    if (info.qp_iterations > qp_max) qp_max = info.qp_iterations;
    if (best > worst_us) {
      worst_us = best;
      worst_rti = use_rti;
      memcpy(wx, x, sizeof wx);
      memcpy(wt, tau, sizeof wt);
      memcpy(wp, prev, sizeof wp);
      wr = roll_d;
    }
  }
  printf("{\"inputs\": %ld, \"seed\": %llu, \"repeats\": %d, \"converged\": %d, \"not_converged\": %d, "
         "\"clipped\": %d, \"invalid_input\": %d, \"bad_status\": %d, \"out_of_bounds\": %d, "
         "\"good_roll_beyond_tol\": %d, \"worst_good_roll_over_scale\": %.3e, \"over_work_bound\": %d, "
         "\"max_iterations\": %d, \"max_qp_iterations\": %d, \"max_evaluations\": %d, \"bound_iterations\": %d, "
         "\"bound_qp_iterations\": %d, \"bound_evaluations\": %d, "
         "\"mean_us\": %.3f, \"worst_us\": %.3f, \"worst_rti\": %d, \"worst_input\": {\"x\": [",
         n, seed, repeats, status_n[0], status_n[1], status_n[2], status_n[3], bad_status, bad_bounds, bad_roll,
         worst_roll_good, over_work, it_max, qp_max, ev_max, 2 * SUPERCAV_ALLOC_MAX_ITER, 2 * SUPERCAV_ALLOC_QP_BUDGET,
         EVAL_BOUND,
         n > 0 ? total_us / (double)n : 0.0, worst_us, worst_rti);
  for (i = 0; i < SUPERCAV_ALLOC_NX; ++i) printf("%s%.17g", i ? ", " : "", wx[i]);
  printf("], \"tau_d\": [");
  for (i = 0; i < SUPERCAV_ALLOC_NTAU; ++i) printf("%s%.17g", i ? ", " : "", wt[i]);
  printf("], \"delta_prev\": [");
  for (i = 0; i < SUPERCAV_ALLOC_NDELTA; ++i) printf("%s%.17g", i ? ", " : "", wp[i]);
  printf("], \"roll_d\": %.17g}}\n", wr);
  return (bad_status || bad_bounds || bad_roll || over_work) ? 1 : 0;
}
