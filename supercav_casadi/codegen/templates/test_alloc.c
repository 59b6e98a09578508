/* test_alloc.c -- checks the generated allocator against Ipopt reference
 * solutions and times it in a pure C loop. Prints one JSON line.
 *
 *   ./test_alloc [repeats]         checks + timing (reachable, saturated, absurd inputs)
 *   ./test_alloc --dump            every shipped case's status, iterations and deflections (%a)
 *   ./test_alloc --compare A B     two dumps agree bit for bit (statuses, iterations, deflections)
 */
#define _POSIX_C_SOURCE 199309L
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "alloc_cases.h"
#include "supercav_alloc.h"

static double now_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

static int cmp(const void* a, const void* b) {
  double x = *(const double*)a, y = *(const double*)b;
  return (x > y) - (x < y);
}

static int within_bounds(const double* d) {
  int i;
  for (i = 0; i < SUPERCAV_ALLOC_NDELTA; ++i) {
    if (!(fabs(d[i]) <= SUPERCAV_ALLOC_DELTA_MAX[i])) return 0;
  }
  return 1;
}

static supercav_alloc_workspace ws;

/* the saturated variant of case k: every target `fac` times its scale, signs from k */
static void saturated(int k, double fac, double tau[SUPERCAV_ALLOC_NTAU]) {
  int i;
  for (i = 0; i < SUPERCAV_ALLOC_NTAU; ++i) tau[i] = ((k + i) % 2 ? fac : -fac) * SUPERCAV_ALLOC_SCALE[i];
}

static const double SAT_FACTORS[4] = {2.0, 10.0, 100.0, 1000.0};

/* one line of a dump: case, variant, status, iterations, deflections in hex (exact) */
static void dump_line(int k, int v, supercav_alloc_status s, const supercav_alloc_info* info, const double* delta) {
  int i;
  printf("%d %d %d %d", k, v, (int)s, info->iterations);
  for (i = 0; i < SUPERCAV_ALLOC_NDELTA; ++i) printf(" %a", delta[i]);
  printf("\n");
}

/* variants 0-4: the reference case and its saturated variants (2x-1000x);
 * 5, 6: each closed-loop case in the converged and the real-time-iteration mode */
static int dump(void) {
  int k, v;
  double delta[SUPERCAV_ALLOC_NDELTA], tau[SUPERCAV_ALLOC_NTAU];
  supercav_alloc_info info;
  for (k = 0; k < ALLOC_NCASES; ++k) {
    for (v = 0; v < 5; ++v) {
      supercav_alloc_status s;
      if (v == 0) {
        s = supercav_alloc_solve(alloc_x[k], alloc_tau[k], alloc_prev[k], delta, &info, &ws);
      } else {
        saturated(k, SAT_FACTORS[v - 1], tau);
        s = supercav_alloc_solve(alloc_x[k], tau, alloc_prev[k], delta, &info, &ws);
      }
      dump_line(k, v, s, &info, delta);
    }
  }
#if ALLOC_NCL > 0
  {
    supercav_alloc_options rti = {0, 0, 1};
    for (k = 0; k < ALLOC_NCL; ++k) {
      supercav_alloc_status s = supercav_alloc_solve_roll(cl_x[k], cl_tau[k], cl_roll[k], cl_prev[k], delta, &info, &ws);
      dump_line(k, 5, s, &info, delta);
      s = supercav_alloc_solve_opt(cl_x[k], cl_tau[k], cl_roll[k], cl_prev[k], &rti, delta, &info, &ws);
      dump_line(k, 6, s, &info, delta);
    }
  }
#endif
  return 0;
}

/* Two dumps: bit for bit (memcmp of the parsed doubles: %a reads back exactly, and -0
 * differs from 0), the largest deflection difference, the first differing line. */
static int compare(const char* fa, const char* fb) {
  FILE* a = fopen(fa, "r");
  FILE* b = fopen(fb, "r");
  int n = 0, bad_status = 0, bad_iter = 0, bits = 0, first = -1, i;
  double max_diff = 0.0;
  if (!a || !b) return 2;
  for (;;) {
    int ka, va, sa, ia, kb, vb, sb, ib, differ = 0;
    double da[SUPERCAV_ALLOC_NDELTA], db[SUPERCAV_ALLOC_NDELTA];
    if (fscanf(a, "%d %d %d %d", &ka, &va, &sa, &ia) != 4) break;
    if (fscanf(b, "%d %d %d %d", &kb, &vb, &sb, &ib) != 4) { bad_status = -1; break; }
    for (i = 0; i < SUPERCAV_ALLOC_NDELTA; ++i) {
      if (fscanf(a, "%la", &da[i]) != 1 || fscanf(b, "%la", &db[i]) != 1) return 2;
      if (fabs(da[i] - db[i]) > max_diff) max_diff = fabs(da[i] - db[i]);
    }
    if (ka != kb || va != vb || sa != sb) ++bad_status, differ = 1;
    if (ia != ib) ++bad_iter, differ = 1;
    if (memcmp(da, db, sizeof da) != 0) differ = 1;
    if (differ) {
      ++bits;
      if (first < 0) first = n;
    }
    ++n;
  }
  fclose(a);
  fclose(b);
  printf("{\"compared\": %d, \"bit_differences\": %d, \"first_difference_line\": %d, \"max_delta_diff_rad\": %.3e, "
         "\"status_differences\": %d, \"iteration_differences\": %d}\n", n, bits, first, max_diff, bad_status, bad_iter);
  return (n == ALLOC_NCASES * 5 + 2 * ALLOC_NCL && bits == 0) ? 0 : 1;
}

static void stats(const char* name, double* t, int n, int last) {
  qsort(t, (size_t)n, sizeof(double), cmp);
  printf("\"%s\": {\"n\": %d, \"median_us\": %.3f, \"p99_us\": %.3f, \"p999_us\": %.3f, \"max_us\": %.3f}%s", name,
         n, t[n / 2], t[(int)(0.99 * (n - 1))], t[(int)(0.999 * (n - 1))], t[n - 1], last ? "" : ", ");
}

int main(int argc, char** argv) {
  int repeats, k, i, r, v, failures = 0, disagree = 0, not_conv = 0, bad_bounds = 0, bad_invalid = 0;
  int it_max = 0, it_sat_max = 0, it_abs_max = 0, sat_clipped = 0, sat_n = 0;
  int abs_status[4] = {0, 0, 0, 0}; /* the absurd inputs' statuses (docs/allocation.md quotes them) */
  double max_err = 0.0, max_obj_gap = 0.0, max_roll = 0.0;
  double delta[SUPERCAV_ALLOC_NDELTA];
  supercav_alloc_info info;
  double *times, *times_sat, *times_abs;
  int n_times = 0, n_sat = 0, n_abs = 0;
  static const double absurd[] = {1e10, -1e10, 1e30, -1e30, 1e300, -1e300, DBL_MAX, -DBL_MAX, 0.0, 1e-310};

  if (argc > 1 && strcmp(argv[1], "--dump") == 0) return dump();
  if (argc > 3 && strcmp(argv[1], "--compare") == 0) return compare(argv[2], argv[3]);
  repeats = argc > 1 ? atoi(argv[1]) : 20;
  if (repeats < 1) repeats = 1;

  /* 1. agreement with the Ipopt reference on reachable cases */
  for (k = 0; k < ALLOC_NCASES; ++k) {
    supercav_alloc_status s =
        supercav_alloc_solve(alloc_x[k], alloc_tau[k], alloc_prev[k], delta, &info, &ws);
    double err = 0.0;
    for (i = 0; i < SUPERCAV_ALLOC_NDELTA; ++i) {
      double e = fabs(delta[i] - alloc_ref[k][i]);
      if (e > err) err = e;
    }
    if (!within_bounds(delta)) ++bad_bounds;
    if (s != SUPERCAV_ALLOC_CONVERGED) ++not_conv;
    if (info.iterations > it_max) it_max = info.iterations;
    if (fabs(info.roll) / SUPERCAV_ALLOC_SCALE[1] > max_roll) max_roll = fabs(info.roll) / SUPERCAV_ALLOC_SCALE[1];
    if (err > max_err) max_err = err;
    if (err > 1e-5) {
      double gap = fabs(info.objective - alloc_ref_obj[k]) / (1e-12 + fabs(alloc_ref_obj[k]));
      if (gap > max_obj_gap) max_obj_gap = gap;
      if (gap > 1e-6) ++disagree;
    }
  }
  /* 2. unreachable, NaN and infinite inputs stay within bounds with the right status */
  for (k = 0; k < ALLOC_NCASES; ++k) {
    double tau[SUPERCAV_ALLOC_NTAU], x[SUPERCAV_ALLOC_NX];
    supercav_alloc_status s;
    for (v = 0; v < 4; ++v) {
      saturated(k, SAT_FACTORS[v], tau);
      s = supercav_alloc_solve(alloc_x[k], tau, alloc_prev[k], delta, &info, &ws);
      if (!within_bounds(delta)) ++bad_bounds;
      if (s == SUPERCAV_ALLOC_CONVERGED || s == SUPERCAV_ALLOC_INVALID_INPUT) ++bad_invalid;
      if (s == SUPERCAV_ALLOC_CLIPPED) {
        ++sat_clipped;
        if (fabs(info.roll) / SUPERCAV_ALLOC_SCALE[1] > max_roll) max_roll = fabs(info.roll) / SUPERCAV_ALLOC_SCALE[1];
      }
      ++sat_n;
      if (info.iterations > it_sat_max) it_sat_max = info.iterations;
    }
    for (i = 0; i < SUPERCAV_ALLOC_NX; ++i) x[i] = alloc_x[k][i];
    x[k % SUPERCAV_ALLOC_NX] = (k % 2) ? NAN : -INFINITY;
    s = supercav_alloc_solve(x, alloc_tau[k], alloc_prev[k], delta, &info, &ws);
    if (!within_bounds(delta) || s != SUPERCAV_ALLOC_INVALID_INPUT) ++bad_invalid;
  }
  failures = disagree + bad_bounds + bad_invalid;

  /* 3. timing: every case, `repeats` times, one clock reading per solve */
  times = (double*)malloc(sizeof(double) * (size_t)(repeats * ALLOC_NCASES));
  times_sat = (double*)malloc(sizeof(double) * (size_t)(repeats * ALLOC_NCASES));
  times_abs = (double*)malloc(sizeof(double) * (size_t)(ALLOC_NCASES * 22 * 10));
  if (!times || !times_sat || !times_abs) return 2;
  for (r = 0; r < repeats; ++r) {
    for (k = 0; k < ALLOC_NCASES; ++k) {
      double t0 = now_us(), tau[SUPERCAV_ALLOC_NTAU];
      supercav_alloc_solve(alloc_x[k], alloc_tau[k], alloc_prev[k], delta, &info, &ws);
      times[n_times++] = now_us() - t0;
      saturated(k, SAT_FACTORS[(k + r) % 4], tau);
      t0 = now_us();
      supercav_alloc_solve(alloc_x[k], tau, alloc_prev[k], delta, &info, &ws);
      times_sat[n_sat++] = now_us() - t0;
    }
  }
  /* absurd but finite (and u = 0, subnormal) values in every input position */
  for (k = 0; k < ALLOC_NCASES && k < 10; ++k) {
    for (i = 0; i < 22; ++i) {
      for (v = 0; v < 10; ++v) {
        double x[SUPERCAV_ALLOC_NX], tau[SUPERCAV_ALLOC_NTAU], prev[SUPERCAV_ALLOC_NDELTA], t0;
        supercav_alloc_status s;
        memcpy(x, alloc_x[k], sizeof x);
        memcpy(tau, alloc_tau[k], sizeof tau);
        memcpy(prev, alloc_prev[k], sizeof prev);
        if (i < 12) x[i] = absurd[v];
        else if (i < 16) tau[i - 12] = absurd[v];
        else prev[i - 16] = absurd[v];
        /* per input the fastest of 5 calls: the input's cost without preemption noise */
        for (r = 0; r < 5; ++r) {
          double dt;
          t0 = now_us();
          s = supercav_alloc_solve(x, tau, prev, delta, &info, &ws);
          dt = now_us() - t0;
          if (r == 0 || dt < times_abs[n_abs]) times_abs[n_abs] = dt;
        }
        ++n_abs;
        if (info.iterations > it_abs_max) it_abs_max = info.iterations;
        if (!within_bounds(delta)) ++bad_bounds;
        if ((int)s < 0 || (int)s > 3) ++bad_invalid;
        else ++abs_status[(int)s];
      }
    }
  }
  qsort(times, (size_t)n_times, sizeof(double), cmp);
  printf("{\"cases\": %d, \"max_delta_err_rad\": %.3e, \"max_objective_gap\": %.3e, \"disagree\": %d, "
         "\"not_converged\": %d, \"out_of_bounds\": %d, \"bad_status\": %d, \"solves_timed\": %d, "
         "\"max_iterations\": %d, \"saturated_cases\": %d, \"saturated_clipped\": %d, "
         "\"saturated_max_iterations\": %d, \"absurd_max_iterations\": %d, \"absurd_statuses\": {\"converged\": %d, "
         "\"not_converged\": %d, \"clipped\": %d, \"invalid_input\": %d}, \"max_roll_over_scale\": %.3e, \"median_us\": %.3f, \"p99_us\": %.3f, ",
         ALLOC_NCASES, max_err, max_obj_gap, disagree, not_conv, bad_bounds, bad_invalid, n_times, it_max, sat_n,
         sat_clipped, it_sat_max, it_abs_max, abs_status[0], abs_status[1], abs_status[2], abs_status[3], max_roll, times[n_times / 2], times[(int)(0.99 * (n_times - 1))]);
  stats("reachable", times, n_times, 0);
  stats("saturated", times_sat, n_sat, 0);
  stats("absurd", times_abs, n_abs, 1);
#if ALLOC_NCL > 0
  /* 4. closed-loop cases: the converged and the real-time-iteration mode, each
   * call warm-started from the deflections applied over the previous step */
  {
    int n_cl = ALLOC_NCL, cl_conv = 0, cl_rti_conv = 0, cl_rti_iter_limit = 0, cl_bad = 0;
    double cl_gap = 0.0, cl_loop_gap = 0.0, *t_conv, *t_rti, *tmin_conv, *tmin_rti;
    supercav_alloc_options rti = {0, 0, 1};
    int m = 0;
    t_conv = (double*)malloc(sizeof(double) * (size_t)(repeats * (n_cl > 0 ? n_cl : 1)));
    t_rti = (double*)malloc(sizeof(double) * (size_t)(repeats * (n_cl > 0 ? n_cl : 1)));
    if (!t_conv || !t_rti) return 2;
    for (k = 0; k < n_cl; ++k) {
      double dc[SUPERCAV_ALLOC_NDELTA], dr[SUPERCAV_ALLOC_NDELTA];
      supercav_alloc_status sc, sr;
      sc = supercav_alloc_solve_roll(cl_x[k], cl_tau[k], cl_roll[k], cl_prev[k], dc, &info, &ws);
      sr = supercav_alloc_solve_opt(cl_x[k], cl_tau[k], cl_roll[k], cl_prev[k], &rti, dr, &info, &ws);
      if (sc == SUPERCAV_ALLOC_CONVERGED || sc == SUPERCAV_ALLOC_CLIPPED) ++cl_conv;
      if (sr == SUPERCAV_ALLOC_CONVERGED || sr == SUPERCAV_ALLOC_CLIPPED) ++cl_rti_conv;
      if (info.flags & SUPERCAV_ALLOC_FLAG_ITER_LIMIT) ++cl_rti_iter_limit;
      if (!within_bounds(dc) || !within_bounds(dr) || sr == SUPERCAV_ALLOC_INVALID_INPUT) ++cl_bad;
      for (i = 0; i < SUPERCAV_ALLOC_NDELTA; ++i) {
        if (fabs(dc[i] - dr[i]) > cl_gap) cl_gap = fabs(dc[i] - dr[i]);
        if (sc == SUPERCAV_ALLOC_CONVERGED && fabs(dc[i] - cl_next[k][i]) > cl_loop_gap) cl_loop_gap = fabs(dc[i] - cl_next[k][i]);
      }
    }
    /* per case also the fastest of the repeats: its cost without preemption by other jobs */
    tmin_conv = (double*)malloc(sizeof(double) * (size_t)(n_cl > 0 ? n_cl : 1));
    tmin_rti = (double*)malloc(sizeof(double) * (size_t)(n_cl > 0 ? n_cl : 1));
    if (!tmin_conv || !tmin_rti) return 2;
    for (r = 0; r < repeats; ++r) {
      for (k = 0; k < n_cl; ++k) {
        double t0 = now_us();
        supercav_alloc_solve_roll(cl_x[k], cl_tau[k], cl_roll[k], cl_prev[k], delta, &info, &ws);
        t_conv[m] = now_us() - t0;
        t0 = now_us();
        supercav_alloc_solve_opt(cl_x[k], cl_tau[k], cl_roll[k], cl_prev[k], &rti, delta, &info, &ws);
        t_rti[m] = now_us() - t0;
        if (r == 0 || t_conv[m] < tmin_conv[k]) tmin_conv[k] = t_conv[m];
        if (r == 0 || t_rti[m] < tmin_rti[k]) tmin_rti[k] = t_rti[m];
        ++m;
      }
    }
    failures += cl_bad;
    printf(", \"closed_loop\": {\"cases\": %d, \"rti_iter\": %d, \"converged_mode_converged\": %d, "
           "\"rti_converged\": %d, \"rti_iteration_limit\": %d, \"rti_vs_converged_max_rad\": %.3e, "
           "\"converged_vs_loop_max_rad\": %.3e, \"bad\": %d, ",
           n_cl, SUPERCAV_ALLOC_RTI_ITER, cl_conv, cl_rti_conv, cl_rti_iter_limit, cl_gap, cl_loop_gap, cl_bad);
    if (m > 0) {
      stats("cl_converged", t_conv, m, 0);
      stats("cl_rti", t_rti, m, 0);
      stats("cl_converged_fastest", tmin_conv, n_cl, 0);
      stats("cl_rti_fastest", tmin_rti, n_cl, 1);
    } else {
      printf("\"cl_converged\": null, \"cl_rti\": null");
    }
    printf("}");
    free(t_conv);
    free(t_rti);
    free(tmin_conv);
    free(tmin_rti);
  }
#else
  printf(", \"closed_loop\": null");
#endif
  printf("}\n");
  free(times);
  free(times_sat);
  free(times_abs);
  return failures ? 1 : 0;
}
