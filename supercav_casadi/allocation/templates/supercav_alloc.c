/*
 * supercav_alloc.c -- the bounded allocation solver (hand-written, C99).
 *
 * The CasADi-generated file supercav_alloc_gen.c supplies only pure model
 * functions of (delta, x): the actuator forces tau, the roll moment, their
 * Jacobians and Hessians.  Everything else is here: an SQP on
/*@theta{*/
 * (In this build the model functions take a third input, theta: the free
 * model parameters of the call, kept in the workspace like x.)
/*}@theta*/
 *
 *   min  sum_i w_i ((tau_i - tau_d,i)/s_i)^2 + mu sum_j ((delta_j - prev_j)/m_j)^2
 *   s.t. (roll - roll_d)/M = 0,   -m <= delta <= m,
 *
 * each subproblem a convex QP in 6 variables with 1 equality and box bounds,
 * solved exactly by a primal active-set method.  The Hessian is Gauss-Newton
 * while the residual is small (reachable targets) and the exact Lagrangian
 * Hessian once the residual is large (unreachable targets, where Gauss-Newton
 * is only linearly convergent), whenever that Hessian is positive definite on
 * the free deflections; an l1 merit line search globalises the step.
 *
 * Every loop has a fixed bound (SQP iterations, QP active-set changes, line
 * search halvings), so one call costs at most a fixed number of model
 * evaluations.  No static or global mutable data: all scratch lives in the
 * caller's supercav_alloc_workspace (reentrant, thread-safe per workspace).
 */
#include "supercav_alloc.h"
#include "supercav_alloc_gen.h"

#include <math.h>

const double SUPERCAV_ALLOC_DELTA_MAX[SUPERCAV_ALLOC_NDELTA] = {@DELTA_MAX@};
const double SUPERCAV_ALLOC_SCALE[SUPERCAV_ALLOC_NTAU] = {@SCALE@};
static const double W_TAU[SUPERCAV_ALLOC_NTAU] = {@WEIGHTS@};
static const double MU = @MU@;
const double SUPERCAV_ALLOC_THETA_NOMINAL[SUPERCAV_ALLOC_NTHETA] = {@THETA_NOMINAL@}; /*@theta*/

#define N SUPERCAV_ALLOC_NDELTA
#define NT SUPERCAV_ALLOC_NTAU
#define NX SUPERCAV_ALLOC_NX
/* Targets further than this (in units of the scales) from what the actuators
 * produce at the warm start are pulled in along the same direction: the best
 * fit is then unchanged to ~1e-6 relative and nothing overflows. */
#define TARGET_CLIP 1e6
/* Model outputs (scaled forces, their slopes) beyond this are refused as out
 * of the model's range (absurd states): the products in the QP would overflow. */
#define MODEL_RANGE 1e100
/* exact-Hessian phase once the objective exceeds this (Gauss-Newton below) */
#define F_EXACT 1e-6
/* A converged-mode start whose objective is at most this (a residual of about 0.1 of the
 * scales: a closed loop's warm start, whose target moved by less) stays Gauss-Newton while the
 * objective stays below it: it converges in as few iterations as with an exact first step,
 * without the Hessian call.  A farther start keeps F_EXACT (along the curved valley of
 * near-exact fits Gauss-Newton creeps), and so does the real-time mode (its one or two
 * iterations need the exact first step). */
#define F_WARM 1e-2
#define LS_C1 1e-4
#define NM_MEMORY 4

static int all_finite(const double* v, int n) {
  int i;
  for (i = 0; i < n; ++i) {
    if (!isfinite(v[i])) return 0;
  }
  return 1;
}

static double clip(double v, double lim) {
  if (!isfinite(v)) return 0.0; /* NaN or inf: no information, use the neutral deflection */
  return v > lim ? lim : (v < -lim ? -lim : v);
}

static double dmax(double a, double b) { return a > b ? a : b; }

const char* supercav_alloc_status_name(supercav_alloc_status s) {
  switch (s) {
    case SUPERCAV_ALLOC_CONVERGED: return "converged";
    case SUPERCAV_ALLOC_NOT_CONVERGED: return "not_converged";
    case SUPERCAV_ALLOC_CLIPPED: return "clipped";
    case SUPERCAV_ALLOC_INVALID_INPUT: return "invalid_input";
  }
  return "unknown";
}

unsigned long supercav_alloc_workspace_size(void) { return (unsigned long)sizeof(supercav_alloc_workspace); }

/* ---- model evaluations (CasADi-generated, pure) --------------------------- */

/* tau, roll at d; returns 0 when finite and within the model's range */
static int eval_value(supercav_alloc_workspace* ws, const double* d, double* tau, double* roll) {
  ++ws->evals;
  ws->arg[0] = d; ws->arg[1] = ws->x; /*@nominal*/
  ws->arg[0] = d; ws->arg[1] = ws->x; ws->arg[2] = ws->theta; /*@theta*/
  ws->res[0] = tau; ws->res[1] = roll;
  if (alloc_model_value(ws->arg, ws->res, ws->iw, ws->w, 0) != 0) return 1;
  return !(all_finite(tau, NT) && isfinite(*roll));
}

/* the slopes of the roll moment beyond the model's range (absurd states) */
static int roll_slopes_out_of_range(const double* groll) {
  int i;
  for (i = 0; i < N; ++i) {
    if (fabs(groll[i]) / SUPERCAV_ALLOC_SCALE[1] > MODEL_RANGE) return 1;
  }
  return 0;
}

/* tau, roll and their Jacobians at d (into ws->tau, jtau, roll, groll); returns 0
 * when all are finite and within the model's range, 2 when only tau and roll are
 * (what eval_value would have accepted: the line search's trial point), 1 otherwise.
 * tau and roll are bit for bit those of eval_value at d (the same operations). */
static int eval_first_at(supercav_alloc_workspace* ws, const double* d) {
  int i, k;
  double m[NT];
  ++ws->evals;
  ws->arg[0] = d; ws->arg[1] = ws->x; /*@nominal*/
  ws->arg[0] = d; ws->arg[1] = ws->x; ws->arg[2] = ws->theta; /*@theta*/
  ws->res[0] = ws->tau; ws->res[1] = ws->jtau; ws->res[2] = &ws->roll; ws->res[3] = ws->groll;
  if (alloc_model_jac(ws->arg, ws->res, ws->iw, ws->w, 0) != 0) return 1;
  if (!all_finite(ws->tau, NT) || !isfinite(ws->roll)) return 1;
  if (!all_finite(ws->jtau, NT * N) || !all_finite(ws->groll, N)) return 2;
  /* the largest scaled slope, kept for the iteration's tolerances: one maximum per output
   * (independent chains; a maximum is exact in any order) */
  for (i = 0; i < NT; ++i) m[i] = 0.0;
  for (k = 0; k < N; ++k) {
    for (i = 0; i < NT; ++i) m[i] = dmax(m[i], fabs(ws->jtau[k * NT + i]) / SUPERCAV_ALLOC_SCALE[i]);
  }
  ws->jt_max = m[0];
  for (i = 1; i < NT; ++i) ws->jt_max = dmax(ws->jt_max, m[i]);
  if (ws->jt_max > MODEL_RANGE) return 2;
  return roll_slopes_out_of_range(ws->groll) ? 2 : 0;
}

/* tau, roll and their Jacobians at ws->d; returns 0 when finite and within the model's range */
static int eval_first(supercav_alloc_workspace* ws) { return eval_first_at(ws, ws->d) != 0; }

/* the roll moment and its gradient alone at ws->d (the projection's Newton steps, which read
 * nothing else: about half of eval_first's operations), bit for bit eval_first's */
static int eval_roll(supercav_alloc_workspace* ws) {
  ++ws->evals;
  ws->arg[0] = ws->d; ws->arg[1] = ws->x; /*@nominal*/
  ws->arg[0] = ws->d; ws->arg[1] = ws->x; ws->arg[2] = ws->theta; /*@theta*/
  ws->res[0] = &ws->roll; ws->res[1] = ws->groll;
  if (alloc_model_roll(ws->arg, ws->res, ws->iw, ws->w, 0) != 0) return 1;
  return !isfinite(ws->roll) || !all_finite(ws->groll, N) || roll_slopes_out_of_range(ws->groll);
}

/* Hessians of tau_0..3 and roll at ws->d (5 dense 6x6 blocks) */
static int eval_second(supercav_alloc_workspace* ws) {
  ++ws->evals;
  ws->arg[0] = ws->d; ws->arg[1] = ws->x; /*@nominal*/
  ws->arg[0] = ws->d; ws->arg[1] = ws->x; ws->arg[2] = ws->theta; /*@theta*/
  ws->res[0] = ws->hess;
  if (alloc_model_hess(ws->arg, ws->res, ws->iw, ws->w, 0) != 0) return 1;
  return !all_finite(ws->hess, 5 * N * N);
}

/* objective and scaled roll violation from tau, roll at d */
static double objective(const supercav_alloc_workspace* ws, const double* d, const double* tau, double* r) {
  double f = 0.0, e;
  int i;
  for (i = 0; i < NT; ++i) {
    r[i] = (tau[i] - ws->tau_d[i]) / SUPERCAV_ALLOC_SCALE[i];
    f += W_TAU[i] * r[i] * r[i];
  }
  for (i = 0; i < N; ++i) {
    e = (d[i] - ws->prev[i]) / ws->lim[i];
    f += MU * e * e;
  }
  return f;
}

static double roll_violation(const supercav_alloc_workspace* ws, double roll) {
  return (roll - ws->roll_d) / SUPERCAV_ALLOC_SCALE[1];
}

/* ---- dense linear algebra, n <= 6 ---------------------------------------- */

/* Cholesky of the rows/columns `idx[0..m-1]` of the 6x6 matrix H (row-major)
 * into L (m x m, row-major); returns 0 if positive definite. */
static int cholesky(const double* H, const int* idx, int m, double* L) {
  int i, j, k;
  double s, dmx = 0.0;
  for (i = 0; i < m; ++i) dmx = dmax(dmx, fabs(H[idx[i] * N + idx[i]]));
  for (i = 0; i < m; ++i) {
    for (j = 0; j <= i; ++j) {
      s = H[idx[i] * N + idx[j]];
      for (k = 0; k < j; ++k) s -= L[i * N + k] * L[j * N + k];
      if (i == j) {
        if (!(s > 1e-13 * dmx) || !isfinite(s)) return 1;
        L[i * N + i] = sqrt(s);
      } else {
        L[i * N + j] = s / L[j * N + j];
      }
    }
  }
  return 0;
}

static void chol_solve(const double* L, int m, const double* b, double* y) {
  int i, k;
  double s;
  for (i = 0; i < m; ++i) {
    s = b[i];
    for (k = 0; k < i; ++k) s -= L[i * N + k] * y[k];
    y[i] = s / L[i * N + i];
  }
  for (i = m - 1; i >= 0; --i) {
    s = y[i];
    for (k = i + 1; k < m; ++k) s -= L[k * N + i] * y[k];
    y[i] = s / L[i * N + i];
  }
}

/* equality multiplier: least-squares fit of H p + g + nu a = 0 on the free set
 * (on the whole set at a vertex, where no variable is free) */
static double fit_nu(const double* H, const int* idx, int m, const double* g, const double* a, const double* p) {
  int i, j, k;
  double num = 0.0, den = 0.0, v;
  for (i = 0; i < m; ++i) {
    j = idx[i];
    v = g[j];
    for (k = 0; k < N; ++k) v += H[j * N + k] * p[k];
    num += a[j] * v;
    den += a[j] * a[j];
  }
  if (m == 0) {
    for (j = 0; j < N; ++j) { num += a[j] * g[j]; den += a[j] * a[j]; }
  }
  return den > 0.0 ? -num / den : 0.0;
}

/* Equality-constrained step on the free set idx[0..m-1]: min 1/2 p'Hp + g'p
 * s.t. a_F'p = 0, other p = 0, by the null-space method (eliminating the free
 * variable with the largest |a_j|), so only the reduced Hessian needs to be
 * positive definite.  Returns 1 if it is not.  nu: the equality multiplier,
 * least-squares fit of H p + g + nu a = 0 on the free set. */
static int eqp(const double* H, const int* idx, int m, const double* g, const double* a, double* p, double* nu) {
  int i, j, k = -1, zi[N], mz = 0, kk;
  double amax = 0.0, Hr[N * N], gr[N], y[N], L[N * N], v, c[N];
  int ridx[N];
  for (j = 0; j < N; ++j) p[j] = 0.0;
  for (i = 0; i < m; ++i) {
    if (fabs(a[idx[i]]) > amax) { amax = fabs(a[idx[i]]); k = i; }
  }
  /* a_F negligible: the equality does not involve the free variables */
  if (!(amax > 1e-300)) k = -1;
  for (i = 0; i < m; ++i) {
    if (i != k) zi[mz++] = idx[i];
  }
  kk = k >= 0 ? idx[k] : -1;
  for (i = 0; i < mz; ++i) c[i] = kk >= 0 ? a[zi[i]] / a[kk] : 0.0;
  /* Z columns: e_i - (a_i / a_k) e_k; Hr = Z'HZ, gr = Z'g */
  for (i = 0; i < mz; ++i) {
    double ci = c[i];
    gr[i] = g[zi[i]] - (kk >= 0 ? ci * g[kk] : 0.0);
    for (j = 0; j < mz; ++j) {
      double cj = c[j];
      double h = H[zi[i] * N + zi[j]];
      if (kk >= 0) h += -cj * H[zi[i] * N + kk] - ci * H[kk * N + zi[j]] + ci * cj * H[kk * N + kk];
      Hr[i * N + j] = h;
    }
    ridx[i] = i;
  }
  if (mz > 0) {
    if (cholesky(Hr, ridx, mz, L)) return 1;
    chol_solve(L, mz, gr, y);
    for (i = 0; i < mz; ++i) p[zi[i]] = -y[i];
    if (kk >= 0) {
      v = 0.0;
      for (i = 0; i < mz; ++i) v += a[zi[i]] * y[i];
      p[kk] = v / a[kk];
    }
  }
  *nu = fit_nu(H, idx, m, g, a, p);
  return 0;
}

/* ---- the QP: min 1/2 p'Hp + q'p  s.t. a'p = b, lo <= p <= hi --------------
 * Primal active-set method from a feasible point.  ws->wset[j]: 0 free,
 * +1 at hi, -1 at lo.  Returns 0 solved, 1 H not positive definite on the
 * free set, 2 active-set change limit.  Output ws->p, ws->nu (equality
 * multiplier), ws->z (bound multipliers, + at hi). */
static int solve_qp(supercav_alloc_workspace* ws, const double* H, const double* q, const double* a, double b,
                    const double* lo, const double* hi, int* qp_iter) {
  int idx[N], m, i, j, it, blk, at_min = 0;
  double gq[N], pp[N];
  double s_lo = 0.0, s_hi = 0.0, theta, nu, alpha, t, pn, worst;
  double* p = ws->p;
  int* wset = ws->wset;

  /* feasible start that keeps the deflections at a bound there (the warm
   * start of the active set): the minimum-norm change of the others that
   * meets the equality; if that leaves the box, p = theta * (the corner of
   * the box extreme in a), which always exists since b is within reach */
  {
    double n2 = 0.0, c;
    int inside = 1;
    for (j = 0; j < N; ++j) {
      wset[j] = hi[j] <= 0.0 ? 1 : (lo[j] >= 0.0 ? -1 : 0);
      if (wset[j] == 0) n2 += a[j] * a[j];
    }
    c = n2 > 1e-300 ? b / n2 : 0.0;
    for (j = 0; j < N; ++j) {
      p[j] = wset[j] == 0 ? c * a[j] : 0.0;
      if (p[j] > hi[j] || p[j] < lo[j]) inside = 0;
    }
    if (!(n2 > 1e-300) && b != 0.0) inside = 0;
    if (inside) goto start;
  }
  for (j = 0; j < N; ++j) {
    s_lo += a[j] > 0 ? a[j] * lo[j] : a[j] * hi[j];
    s_hi += a[j] > 0 ? a[j] * hi[j] : a[j] * lo[j];
  }
  if (b >= 0.0) theta = s_hi > 0.0 ? b / s_hi : 0.0;
  else theta = s_lo < 0.0 ? b / s_lo : 0.0;
  if (theta > 1.0) theta = 1.0;
  for (j = 0; j < N; ++j) {
    double ext = (b >= 0.0) == (a[j] > 0) ? hi[j] : lo[j];
    if (a[j] == 0.0) ext = 0.0;
    p[j] = theta * ext;
    wset[j] = 0;
    if (p[j] >= hi[j]) { p[j] = hi[j]; wset[j] = 1; }
    else if (p[j] <= lo[j]) { p[j] = lo[j]; wset[j] = -1; }
  }
start:
  ws->nu = 0.0;
  for (it = 0; it < SUPERCAV_ALLOC_QP_MAX_ITER; ++it) {
    if (*qp_iter >= SUPERCAV_ALLOC_QP_BUDGET) return 2; /* this start's active-set budget is spent */
    ++*qp_iter;
    for (i = 0; i < N; ++i) {
      gq[i] = q[i];
      for (j = 0; j < N; ++j) gq[i] += H[i * N + j] * p[j];
    }
    m = 0;
    for (j = 0; j < N; ++j) {
      if (wset[j] == 0) idx[m++] = j;
    }
    if (!at_min) {
      if (eqp(H, idx, m, gq, a, pp, &nu)) return 1;
      pn = 0.0;
      t = 0.0;
      for (j = 0; j < N; ++j) { pn = dmax(pn, fabs(pp[j])); t = dmax(t, fabs(p[j])); }
      at_min = pn <= 1e-15 * (1.0 + t);
    }
    if (at_min) {
      /* minimum on the working set: check the signs of the bound multipliers */
      for (j = 0; j < N; ++j) pp[j] = 0.0;
      nu = fit_nu(H, idx, m, gq, a, pp);
      ws->nu = nu;
      blk = -1;
      worst = 0.0;
      for (j = 0; j < N; ++j) {
        double zj = -(gq[j] + nu * a[j]);
        ws->z[j] = wset[j] ? zj : 0.0;
        if (wset[j] == 1 && zj < -worst) { worst = -zj; blk = j; }
        if (wset[j] == -1 && zj > worst) { worst = zj; blk = j; }
      }
      if (blk < 0 || worst <= 1e-14 * (1.0 + fabs(nu))) return 0;
      wset[blk] = 0;
      at_min = 0;
      continue;
    }
    ws->nu = nu;
    alpha = 1.0;
    blk = -1;
    for (j = 0; j < N; ++j) {
      if (wset[j]) continue;
      if (pp[j] > 0.0) {
        t = (hi[j] - p[j]) / pp[j];
        if (t < alpha) { alpha = t; blk = j; }
      } else if (pp[j] < 0.0) {
        t = (lo[j] - p[j]) / pp[j];
        if (t < alpha) { alpha = t; blk = j; }
      }
    }
    if (alpha < 0.0) alpha = 0.0;
    for (j = 0; j < N; ++j) p[j] += alpha * pp[j];
    if (blk >= 0) {
      wset[blk] = pp[blk] > 0.0 ? 1 : -1;
      p[blk] = pp[blk] > 0.0 ? hi[blk] : lo[blk];
    } else {
      at_min = 1; /* a full step reaches the minimum on this working set */
    }
  }
  return 2;
}

/* Second-order correction of a rejected full step (the Maratos effect: the
 * curvature of the roll moment raises |g| at d + p more than the objective
 * falls): a minimum-norm step on the free deflections that cancels g(d + p).
 * On success ws->dt holds the corrected point. */
static int soc(supercav_alloc_workspace* ws, double g_full, double phi_max, double rho) {
  int j;
  double n2 = 0.0, c, rt[NT], rl, r[NT];
  for (j = 0; j < N; ++j) {
    if (ws->wset[j] == 0) n2 += ws->a[j] * ws->a[j];
  }
  if (!(n2 > 1e-300)) return 0;
  c = -g_full / n2;
  for (j = 0; j < N; ++j)
    ws->dt[j] = clip(ws->d[j] + ws->p[j] + (ws->wset[j] == 0 ? c * ws->a[j] : 0.0), ws->lim[j]);
  if (eval_value(ws, ws->dt, rt, &rl)) return 0;
  return objective(ws, ws->dt, rt, r) + rho * fabs(roll_violation(ws, rl)) <= phi_max;
}

/* ---- KKT measure at ws->d with multiplier nu -------------------------------- */
static double stationarity(const supercav_alloc_workspace* ws, double nu, double* lam_x) {
  int j;
  double s = 0.0, v;
  for (j = 0; j < N; ++j) {
    v = ws->grad[j] + nu * ws->a[j];
    lam_x[j] = 0.0;
    if (ws->d[j] >= ws->lim[j] && v <= 0.0) { lam_x[j] = -v; v = 0.0; }
    else if (ws->d[j] <= -ws->lim[j] && v >= 0.0) { lam_x[j] = -v; v = 0.0; }
    s = dmax(s, fabs(v));
  }
  return s;
}

/* objective, roll violation, gradient and (with_h) the Gauss-Newton Hessian at ws->d (first
 * derivatives evaluated); the end point's call needs no Hessian, as no QP follows it */
static void derivatives(supercav_alloc_workspace* ws, double* r, int with_h) {
  int i, j, k;
  double jij;
  ws->f = objective(ws, ws->d, ws->tau, r);
  ws->g = roll_violation(ws, ws->roll);
  for (j = 0; j < N; ++j) {
    double mj = ws->lim[j];
    ws->a[j] = ws->groll[j] / SUPERCAV_ALLOC_SCALE[1];
    ws->grad[j] = 2.0 * MU * (ws->d[j] - ws->prev[j]) / (mj * mj);
    for (k = 0; k < N && with_h; ++k) ws->H[j * N + k] = j == k ? 2.0 * MU / (mj * mj) : 0.0;
  }
  for (i = 0; i < NT; ++i) {
    for (j = 0; j < N; ++j) {
      jij = ws->jtau[j * NT + i] / SUPERCAV_ALLOC_SCALE[i];
      ws->grad[j] += 2.0 * W_TAU[i] * r[i] * jij;
      for (k = 0; k < N && with_h; ++k) ws->H[j * N + k] += 2.0 * W_TAU[i] * jij * ws->jtau[k * NT + i] / SUPERCAV_ALLOC_SCALE[i];
    }
  }
}

/* H = H_GN + nu Hess(roll)/M (+ 2 sum w_i r_i Hess(tau_i)/s_i when `residual`):
 * the exact Lagrangian Hessian, or Gauss-Newton with the roll curvature */
static void exact_hessian(const supercav_alloc_workspace* ws, const double* r, double nu, int residual, double* He) {
  int i, j, k;
  /* the generated Hessian output is 30 x 6, column-major: block i rows 6i..6i+5 */
  for (j = 0; j < N; ++j) {
    for (k = 0; k < N; ++k) {
      double h = ws->H[j * N + k];
      for (i = 0; i < NT && residual; ++i)
        h += 2.0 * W_TAU[i] * r[i] / SUPERCAV_ALLOC_SCALE[i] * ws->hess[k * 5 * N + i * N + j];
      h += nu / SUPERCAV_ALLOC_SCALE[1] * ws->hess[k * 5 * N + NT * N + j];
      He[j * N + k] = h;
    }
  }
}

/* minimum-norm Newton steps on the roll equality over the deflections not at a bound.
 * current: ws->roll and ws->groll already hold the (valid) evaluation at ws->d, so the
 * first step needs none.  The later steps evaluate the roll moment and its slopes alone:
 * the forces' Jacobian they skip is checked by the caller's eval_first at the end point,
 * within ~1e-12 rad of these. */
static void roll_projection(supercav_alloc_workspace* ws, int current) {
  int it, j;
  double n2, gv, step;
  for (it = 0; it < SUPERCAV_ALLOC_PROJ_STEPS; ++it) {
    if (it == 0 && !current && eval_first(ws)) return;
    if (it > 0 && eval_roll(ws)) return;
    gv = roll_violation(ws, ws->roll);
    if (gv == 0.0) return;
    n2 = 0.0;
    for (j = 0; j < N; ++j) {
      double lim = ws->lim[j];
      ws->p[j] = (ws->d[j] > -lim + 1e-9 && ws->d[j] < lim - 1e-9) ? ws->groll[j] / SUPERCAV_ALLOC_SCALE[1] : 0.0;
      n2 += ws->p[j] * ws->p[j];
    }
    if (!(n2 > 1e-300)) return;
    step = -gv / n2;
    for (j = 0; j < N; ++j) ws->d[j] = clip(ws->d[j] + step * ws->p[j], ws->lim[j]);
  }
}

supercav_alloc_status supercav_alloc_solve(const double x[SUPERCAV_ALLOC_NX],
                                           const double tau_d[SUPERCAV_ALLOC_NTAU],
                                           const double delta_prev[SUPERCAV_ALLOC_NDELTA],
                                           double delta[SUPERCAV_ALLOC_NDELTA],
                                           supercav_alloc_info* info,
                                           supercav_alloc_workspace* ws) {
  return supercav_alloc_solve_roll(x, tau_d, 0.0, delta_prev, delta, info, ws);
}

/* One SQP solve from `start` (NULL: delta_prev clipped). */
static supercav_alloc_status solve_from(const double* x, const double* tau_d, double roll_d, const double* delta_prev,
                                        const double* start, double* delta, supercav_alloc_info* info,
                                        supercav_alloc_workspace* ws) {
  int i, j, it = 0, qp_iter = 0, ls, qp, converged = 0, flags = 0, exact_steps = 0, exact;
  int current = 1, trial = 1; /* current: ws's model outputs are those at ws->d, valid */
  double r[NT], rt[NT], lo[N], hi[N], lam_x[N], He[N * N];
  double stat = INFINITY, tol_s, tol_g, jmax, rho = 0.0, phi, phi_t, dphi, alpha, b, s_lo, s_hi, ap, f_t, g_t;
  double emax, roll0, lm = 0.0, phist[NM_MEMORY], rho_hist = -1.0, f_exact = F_EXACT;
  supercav_alloc_status status;

  for (j = 0; j < N; ++j) lam_x[j] = 0.0;
  ws->nu = 0.0;
  ws->evals = 0;
  for (i = 0; i < N; ++i) ws->d[i] = clip(delta_prev[i], ws->lim[i]);
  if (!all_finite(x, NX) || !all_finite(tau_d, NT) || !all_finite(delta_prev, N) || !isfinite(roll_d)) { /*@nominal*/
  if (!all_finite(x, NX) || !all_finite(tau_d, NT) || !all_finite(delta_prev, N) || !isfinite(roll_d) || /*@theta*/
      !all_finite(ws->theta, SUPERCAV_ALLOC_NTHETA)) { /*@theta*/
    flags |= SUPERCAV_ALLOC_FLAG_NONFINITE_INPUT;
    goto invalid;
  }
  for (i = 0; i < NX; ++i) ws->x[i] = x[i];
  for (i = 0; i < N; ++i) ws->prev[i] = delta_prev[i];
  /* from delta_prev (no start given) the Jacobian call at the warm start gives the value too,
   * bit for bit, and its range checks are those the evaluation after the clip would make */
  if (start ? eval_value(ws, ws->d, ws->tau, &roll0) : eval_first(ws)) {
    flags |= SUPERCAV_ALLOC_FLAG_MODEL_RANGE;
    goto invalid;
  }
  if (!start) roll0 = ws->roll;
  /* pull absurd targets in along their direction (see TARGET_CLIP) */
  emax = 0.0;
  for (i = 0; i < NT; ++i) emax = dmax(emax, fabs(tau_d[i] - ws->tau[i]) / SUPERCAV_ALLOC_SCALE[i]);
  for (i = 0; i < NT; ++i) {
    ws->tau_d[i] = tau_d[i];
    if (emax > TARGET_CLIP) ws->tau_d[i] = ws->tau[i] + (tau_d[i] - ws->tau[i]) * (TARGET_CLIP / emax);
  }
  if (emax > TARGET_CLIP) flags |= SUPERCAV_ALLOC_FLAG_TARGET_SCALED;
  ws->roll_d = roll_d;
  if (fabs(roll_d - roll0) / SUPERCAV_ALLOC_SCALE[1] > TARGET_CLIP) {
    ws->roll_d = roll0 + (roll_d > roll0 ? TARGET_CLIP : -TARGET_CLIP) * SUPERCAV_ALLOC_SCALE[1];
    flags |= SUPERCAV_ALLOC_FLAG_TARGET_SCALED;
  }
  if (start) {
    for (i = 0; i < N; ++i) ws->d[i] = clip(start[i], ws->lim[i]);
    if (eval_first(ws)) {
      flags |= SUPERCAV_ALLOC_FLAG_MODEL_RANGE;
      goto invalid;
    }
  }

  for (it = 0; it < ws->max_iter; ++it) {
    derivatives(ws, r, 1);
    jmax = 0.0;
    for (j = 0; j < N; ++j) jmax = dmax(jmax, fabs(ws->a[j]));
    jmax = dmax(jmax, ws->jt_max);
    tol_s = SUPERCAV_ALLOC_KKT_TOL * dmax(1.0, sqrt(ws->f) * dmax(1.0, jmax));
    tol_g = SUPERCAV_ALLOC_KKT_TOL * dmax(1.0, jmax);
    for (j = 0; j < N; ++j) {
      lo[j] = -ws->lim[j] - ws->d[j];
      hi[j] = ws->lim[j] - ws->d[j];
      if (lo[j] > 0.0) lo[j] = 0.0;
      if (hi[j] < 0.0) hi[j] = 0.0;
    }
    /* linearised equality, relaxed to what the box can reach */
    s_lo = s_hi = 0.0;
    for (j = 0; j < N; ++j) {
      s_lo += ws->a[j] > 0 ? ws->a[j] * lo[j] : ws->a[j] * hi[j];
      s_hi += ws->a[j] > 0 ? ws->a[j] * hi[j] : ws->a[j] * lo[j];
    }
    b = -ws->g;
    if (b > s_hi) b = s_hi;
    if (b < s_lo) b = s_lo;
    qp = 1;
    /* exact Hessian unless the objective is tiny (a start near a reachable
     * solution, where Gauss-Newton is fast and needs no second derivatives);
     * a far start otherwise creeps along the curved valley of near-exact fits */
    if (it == 0) f_exact = ws->f <= ws->f_warm ? ws->f_warm : F_EXACT;
    exact = ws->f > f_exact;
    if (exact && eval_second(ws) == 0) {
      /* the exact Hessian; where its reduced part on the QP's free set is not
       * positive definite, shifted by tau I, tau growing tenfold (bounded tries) */
      double hmax = 0.0, shift = 0.0;
      /* the multiplier estimate for the Hessian: least squares at the current
       * point over the deflections not at a bound (first-order, consistent
       * with this iterate rather than with the previous step) */
      double num = 0.0, den = 0.0, nu_h;
      for (j = 0; j < N; ++j) {
        if (ws->d[j] > -ws->lim[j] && ws->d[j] < ws->lim[j]) {
          num += ws->a[j] * ws->grad[j];
          den += ws->a[j] * ws->a[j];
        }
      }
      nu_h = den > 0.0 ? -num / den : ws->nu;
      exact_hessian(ws, r, nu_h, 1, He);
      for (j = 0; j < N; ++j) hmax = dmax(hmax, fabs(He[j * N + j]));
      for (i = 0; i < SUPERCAV_ALLOC_SHIFT_TRIES; ++i) {
        qp = solve_qp(ws, He, ws->grad, ws->a, b, lo, hi, &qp_iter);
        if (qp != 1) break;
        shift = i == 0 ? 1e-6 * hmax : 10.0 * shift;
        for (j = 0; j < N; ++j) He[j * N + j] += i == 0 ? shift : 0.9 * shift;
      }
      if (qp == 0) ++exact_steps;
    }
    if (qp != 0) {
      /* Gauss-Newton with Levenberg-Marquardt damping (grown after short steps) */
      for (j = 0; j < N; ++j) ws->H[j * N + j] += lm;
      qp = solve_qp(ws, ws->H, ws->grad, ws->a, b, lo, hi, &qp_iter);
    }
    if (qp == 1) { flags |= SUPERCAV_ALLOC_FLAG_QP_FAILED; break; }
    if (qp_iter >= SUPERCAV_ALLOC_QP_BUDGET || ws->evals >= SUPERCAV_ALLOC_EVAL_BUDGET) {
      flags |= SUPERCAV_ALLOC_FLAG_WORK_LIMIT;
      break;
    }
    /* convergence at the current point, with the QP's multiplier */
    stat = stationarity(ws, ws->nu, lam_x);
    if (stat <= tol_s && fabs(ws->g) <= tol_g) { converged = 1; break; }
    /* l1 merit line search */
    rho = dmax(rho, 2.0 * fabs(ws->nu) + 1e-8);
    ap = 0.0;
    dphi = 0.0;
    for (j = 0; j < N; ++j) { dphi += ws->grad[j] * ws->p[j]; ap += ws->a[j] * ws->p[j]; }
    dphi += rho * (fabs(ws->g + ap) - fabs(ws->g));
    phi = ws->f + rho * fabs(ws->g);
    /* non-monotone (Grippo-Lampariello-Lucidi): Armijo against the largest of
     * the last NM_MEMORY merit values, so that a full step along a curved valley
     * of near-exact solutions (mu tiny) is taken and corrected next iteration */
    phist[it % NM_MEMORY] = phi;
    for (j = 0; j < NM_MEMORY && j <= it; ++j) phi = dmax(phi, phist[j]);
    if (rho != rho_hist) {
      for (j = 0; j < NM_MEMORY; ++j) phist[j] = ws->f + rho * fabs(ws->g);
      phi = ws->f + rho * fabs(ws->g);
      rho_hist = rho;
    }
    alpha = 1.0;
    for (ls = 0; ls < SUPERCAV_ALLOC_LS_MAX; ++ls) {
      if (ws->evals >= SUPERCAV_ALLOC_EVAL_BUDGET) { ls = SUPERCAV_ALLOC_LS_MAX + 1; break; }
      for (j = 0; j < N; ++j) ws->dt[j] = clip(ws->d[j] + alpha * ws->p[j], ws->lim[j]);
      if (ls == 0) {
        /* the full step is nearly always taken: evaluated with its Jacobian, which the next
         * iteration then needs no call for (the model outputs at ws->d are given up) */
        trial = eval_first_at(ws, ws->dt);
        current = 0;
        for (i = 0; i < NT; ++i) rt[i] = ws->tau[i];
        g_t = ws->roll;
      }
      if (ls == 0 ? trial != 1 : eval_value(ws, ws->dt, rt, &g_t) == 0) {
        f_t = objective(ws, ws->dt, rt, r);
        phi_t = f_t + rho * fabs(roll_violation(ws, g_t));
        if (phi_t <= phi + LS_C1 * alpha * (dphi < 0.0 ? dphi : 0.0) + 1e-15 * fabs(phi)) {
          current = ls == 0; /* ws holds the model at the accepted point (trial 2: out of range) */
          break;
        }
        if (ls == 0 && soc(ws, roll_violation(ws, g_t), phi + LS_C1 * (dphi < 0.0 ? dphi : 0.0) + 1e-15 * fabs(phi),
                           rho)) break;
      }
      alpha *= 0.5;
    }
    if (ls > SUPERCAV_ALLOC_LS_MAX) { flags |= SUPERCAV_ALLOC_FLAG_WORK_LIMIT; break; }
    if (ls == SUPERCAV_ALLOC_LS_MAX) { flags |= SUPERCAV_ALLOC_FLAG_LINE_SEARCH; break; }
    lm = alpha < 1.0 ? dmax(10.0 * lm, 1e-8 * (1.0 + ws->f)) : 0.1 * lm;
    for (j = 0; j < N; ++j) ws->d[j] = ws->dt[j];
    if (current ? trial != 0 : eval_first(ws)) { current = 0; flags |= SUPERCAV_ALLOC_FLAG_MODEL_RANGE; break; }
    current = 1;
  }
  if (it == ws->max_iter) flags |= SUPERCAV_ALLOC_FLAG_ITER_LIMIT;
  /* the roll equality to round-off, whatever happened above */
  roll_projection(ws, current);
  if (eval_first(ws)) {
    flags |= SUPERCAV_ALLOC_FLAG_MODEL_RANGE;
    goto invalid;
  }
  derivatives(ws, r, 0);
  for (j = 0; j < N; ++j) delta[j] = ws->d[j];
  jmax = 0.0;
  for (j = 0; j < N; ++j) jmax = dmax(jmax, fabs(ws->a[j]));
  if (!converged && it == ws->max_iter && !(flags & ~(SUPERCAV_ALLOC_FLAG_ITER_LIMIT | SUPERCAV_ALLOC_FLAG_TARGET_SCALED))) {
    /* stopped by the iteration bound (the real-time mode's normal end): the
     * KKT conditions at the returned point, with the multiplier fitted by least
     * squares on the deflections not at a bound, decide the status */
    double num = 0.0, den = 0.0, jm2 = jmax, nu_f;
    for (j = 0; j < N; ++j) {
      if (ws->d[j] > -ws->lim[j] && ws->d[j] < ws->lim[j]) {
        num += ws->a[j] * ws->grad[j];
        den += ws->a[j] * ws->a[j];
      }
    }
    nu_f = den > 0.0 ? -num / den : ws->nu;
    jm2 = dmax(jm2, ws->jt_max);
    stat = stationarity(ws, nu_f, lam_x);
    if (stat <= SUPERCAV_ALLOC_KKT_TOL * dmax(1.0, sqrt(ws->f) * dmax(1.0, jm2)) &&
        fabs(ws->g) <= SUPERCAV_ALLOC_KKT_TOL * dmax(1.0, jm2)) {
      converged = 1;
      ws->nu = nu_f;
      flags &= ~SUPERCAV_ALLOC_FLAG_ITER_LIMIT;
    }
  }
  /* the roll equality against the roll_d given (not a pulled-in one), in units of the
   * moment scale alone: the KKT tolerances above grow with the slopes, which absurd
   * states make huge, so a good status needs this absolute test as well */
  if (!(fabs(ws->roll - roll_d) / SUPERCAV_ALLOC_SCALE[1] <= SUPERCAV_ALLOC_ROLL_TOL))
    flags |= SUPERCAV_ALLOC_FLAG_ROLL_INFEASIBLE;
  if (!converged) {
    status = SUPERCAV_ALLOC_NOT_CONVERGED;
  } else if (fabs(ws->g) > SUPERCAV_ALLOC_KKT_TOL * dmax(1.0, jmax) || (flags & SUPERCAV_ALLOC_FLAG_ROLL_INFEASIBLE)) {
    status = SUPERCAV_ALLOC_NOT_CONVERGED; /* the roll equality cannot be met within the bounds */
    flags |= SUPERCAV_ALLOC_FLAG_ROLL_INFEASIBLE;
  } else {
    status = SUPERCAV_ALLOC_CONVERGED;
    for (i = 0; i < NT; ++i) {
      if (fabs(tau_d[i] - ws->tau[i]) / SUPERCAV_ALLOC_SCALE[i] > SUPERCAV_ALLOC_REACH_TOL) status = SUPERCAV_ALLOC_CLIPPED;
    }
  }
  if (info) {
    for (i = 0; i < NT; ++i) { info->tau[i] = ws->tau[i]; info->residual[i] = ws->tau[i] - tau_d[i]; }
    info->roll = ws->roll;
    info->stationarity = stat;
    info->objective = objective(ws, ws->d, ws->tau, r);
    info->lam_g = ws->nu;
    for (j = 0; j < N; ++j) info->lam_x[j] = lam_x[j];
    info->iterations = it < ws->max_iter ? it + 1 : it; /* QP subproblems solved */
    info->qp_iterations = qp_iter;
    info->exact_hessian_steps = exact_steps;
    info->flags = flags;
    info->starts = 1;
    info->evaluations = ws->evals;
  }
  return status;

invalid:
  for (i = 0; i < N; ++i) delta[i] = clip(delta_prev[i], ws->lim[i]);
  if (info) {
    for (i = 0; i < NT; ++i) info->tau[i] = info->residual[i] = NAN;
    info->roll = info->stationarity = info->objective = info->lam_g = NAN;
    for (j = 0; j < N; ++j) info->lam_x[j] = NAN;
    info->iterations = it;
    info->qp_iterations = qp_iter;
    info->exact_hessian_steps = exact_steps;
    info->flags = flags;
    info->starts = 1;
    info->evaluations = ws->evals;
  }
  return SUPERCAV_ALLOC_INVALID_INPUT;
}

/* The limits [rad] and the iteration bound of a call into the workspace;
 * returns 0 if the limits are usable (finite, > 0). */
static int set_options(const supercav_alloc_options* opt, supercav_alloc_workspace* ws) {
  int j, ok = 1;
  const double* lim = (opt && opt->delta_max) ? opt->delta_max : SUPERCAV_ALLOC_DELTA_MAX;
  for (j = 0; j < N; ++j) {
    ws->lim[j] = lim[j];
    if (!(isfinite(lim[j]) && lim[j] > 0.0)) ok = 0;
  }
  ws->max_iter = SUPERCAV_ALLOC_MAX_ITER;
  ws->f_warm = (opt && opt->rti) ? F_EXACT : F_WARM;
  if (opt && opt->rti) ws->max_iter = SUPERCAV_ALLOC_RTI_ITER;
  if (opt && opt->max_iter > 0 && opt->max_iter < SUPERCAV_ALLOC_MAX_ITER) ws->max_iter = opt->max_iter;
  return !ok;
}

supercav_alloc_status supercav_alloc_solve_roll(const double x[SUPERCAV_ALLOC_NX],
                                                const double tau_d[SUPERCAV_ALLOC_NTAU],
                                                double roll_d,
                                                const double delta_prev[SUPERCAV_ALLOC_NDELTA],
                                                double delta[SUPERCAV_ALLOC_NDELTA],
                                                supercav_alloc_info* info,
                                                supercav_alloc_workspace* ws) {
  return supercav_alloc_solve_opt(x, tau_d, roll_d, delta_prev, (const supercav_alloc_options*)0, delta, info, ws);
}

supercav_alloc_status supercav_alloc_solve_opt(const double x[SUPERCAV_ALLOC_NX],
                                               const double tau_d[SUPERCAV_ALLOC_NTAU],
                                               double roll_d,
                                               const double delta_prev[SUPERCAV_ALLOC_NDELTA],
                                               const supercav_alloc_options* opt,
                                               double delta[SUPERCAV_ALLOC_NDELTA],
                                               supercav_alloc_info* info,
                                               supercav_alloc_workspace* ws) {
/*@theta{*/
  return supercav_alloc_solve_full(x, tau_d, roll_d, delta_prev, (const double*)0, opt, delta, info, ws);
}

supercav_alloc_status supercav_alloc_solve_theta(const double x[SUPERCAV_ALLOC_NX],
                                                 const double tau_d[SUPERCAV_ALLOC_NTAU],
                                                 double roll_d,
                                                 const double delta_prev[SUPERCAV_ALLOC_NDELTA],
                                                 const double theta[SUPERCAV_ALLOC_NTHETA],
                                                 const supercav_alloc_options* opt,
                                                 double delta[SUPERCAV_ALLOC_NDELTA],
                                                 supercav_alloc_info* info,
                                                 supercav_alloc_workspace* ws) {
  return supercav_alloc_solve_full(x, tau_d, roll_d, delta_prev, theta, opt, delta, info, ws);
}

int supercav_alloc_theta_size(void) { return SUPERCAV_ALLOC_NTHETA; }

/* The solver: every entry point ends here (theta NULL: the model file's values). */
supercav_alloc_status supercav_alloc_solve_full(const double x[SUPERCAV_ALLOC_NX],
                                                const double tau_d[SUPERCAV_ALLOC_NTAU],
                                                double roll_d,
                                                const double delta_prev[SUPERCAV_ALLOC_NDELTA],
                                                const double* theta,
                                                const supercav_alloc_options* opt,
                                                double delta[SUPERCAV_ALLOC_NDELTA],
                                                supercav_alloc_info* info,
                                                supercav_alloc_workspace* ws) {
  const double* th = theta ? theta : SUPERCAV_ALLOC_THETA_NOMINAL;
/*}@theta*/
  supercav_alloc_info i1, i2;
  double d2[N], zero[N];
  int j;
  supercav_alloc_status s1, s2;
  for (j = 0; j < SUPERCAV_ALLOC_NTHETA; ++j) ws->theta[j] = th[j]; /*@theta*/
  if (set_options(opt, ws)) {
    /* unusable limits: the neutral deflections lie within any bounds */
    for (j = 0; j < N; ++j) delta[j] = 0.0;
    if (info) {
      for (j = 0; j < NT; ++j) info->tau[j] = info->residual[j] = NAN;
      info->roll = info->stationarity = info->objective = info->lam_g = NAN;
      for (j = 0; j < N; ++j) info->lam_x[j] = NAN;
      info->iterations = info->qp_iterations = info->exact_hessian_steps = 0;
      info->flags = SUPERCAV_ALLOC_FLAG_BAD_LIMITS;
      info->starts = 0;
      info->evaluations = 0;
    }
    return SUPERCAV_ALLOC_INVALID_INPUT;
  }
  s1 = solve_from(x, tau_d, roll_d, delta_prev, (const double*)0, delta, &i1, ws);
  if ((s1 == SUPERCAV_ALLOC_CLIPPED || s1 == SUPERCAV_ALLOC_NOT_CONVERGED) && !(opt && opt->rti)) {
    /* saturated: the problem is not convex and the best fit may lie in another
     * basin (e.g. the elevators at opposite bounds); a second solve from the
     * neutral deflections, and the better converged answer is kept */
    for (j = 0; j < N; ++j) zero[j] = 0.0;
    s2 = solve_from(x, tau_d, roll_d, delta_prev, zero, d2, &i2, ws);
    if ((s2 == SUPERCAV_ALLOC_CLIPPED || s2 == SUPERCAV_ALLOC_CONVERGED) &&
        (s1 == SUPERCAV_ALLOC_NOT_CONVERGED || i2.objective < i1.objective)) {
      for (j = 0; j < N; ++j) delta[j] = d2[j];
      i2.iterations += i1.iterations;
      i2.qp_iterations += i1.qp_iterations;
      i2.exact_hessian_steps += i1.exact_hessian_steps;
      i2.evaluations += i1.evaluations;
      i2.starts = 2;
      s1 = s2;
      i1 = i2;
    } else {
      i1.iterations += i2.iterations;
      i1.qp_iterations += i2.qp_iterations;
      i1.exact_hessian_steps += i2.exact_hessian_steps;
      i1.evaluations += i2.evaluations;
      i1.starts = 2;
    }
  }
  if (info) *info = i1;
  return s1;
}

/* Without free model parameters the solver is supercav_alloc_solve_opt: theta is not read. */ /*@nominal*/
supercav_alloc_status supercav_alloc_solve_full(const double x[SUPERCAV_ALLOC_NX], /*@nominal*/
                                                const double tau_d[SUPERCAV_ALLOC_NTAU], /*@nominal*/
                                                double roll_d, /*@nominal*/
                                                const double delta_prev[SUPERCAV_ALLOC_NDELTA], /*@nominal*/
                                                const double* theta, /*@nominal*/
                                                const supercav_alloc_options* opt, /*@nominal*/
                                                double delta[SUPERCAV_ALLOC_NDELTA], /*@nominal*/
                                                supercav_alloc_info* info, /*@nominal*/
                                                supercav_alloc_workspace* ws) { /*@nominal*/
  (void)theta; /*@nominal*/
  return supercav_alloc_solve_opt(x, tau_d, roll_d, delta_prev, opt, delta, info, ws); /*@nominal*/
} /*@nominal*/
