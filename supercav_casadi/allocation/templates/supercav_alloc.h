/*
 * supercav_alloc.h -- generated control allocator of a supercavitating vehicle
 * (Yang, Lu & Xu 2023, eqs. 58-59), from supercav_casadi @MODEL@.
 *
 * Self-contained C99: no CasADi runtime, no malloc, no static or global
 * mutable state (reentrant: one workspace per concurrent caller), a fixed
 * bound on the work of one call (at most 2 starts of @MAX_ITER@ SQP iterations, each
 * QP of at most @QP_MAX_ITER@ active-set changes, a line search of at most @LS_MAX@
 * halvings, and per start at most @QP_BUDGET@ active-set changes in all and
 * @EVAL_BUDGET@ model evaluations, + 5 for the final projection).
 *
 * Inputs (SI units, radians):
 *   x[12]          vehicle state  x_E y_E z_E phi psi theta u v w p q r
 *   tau_d[4]       desired generalized forces of cavitator + fins:
 *                  F_h [N] (F_z), M_h [N m] (M_y), F_L [N] (F_y), M_L [N m] (M_z)
 *   delta_prev[6]  previous deflections (warm start and regularisation):
 *                  delta_psi delta_theta delta_r1 delta_r2 delta_e3 delta_e4
 * Outputs:
 *   delta[6]       deflections, ALWAYS within +-SUPERCAV_ALLOC_DELTA_MAX[i] (or the
 *                  run-time limits of supercav_alloc_solve_opt)
 *   info           optional (may be NULL): residuals and diagnostics
 *
 * Solves  min sum_i w_i ((tau_i - tau_d,i)/s_i)^2 + mu sum_j ((delta_j - delta_prev,j)/delta_max,j)^2
 *         s.t. roll moment of the fins = 0 (eq. 59), |delta_j| <= delta_max,j.
 * supercav_alloc_solve_roll() takes a desired roll moment roll_d [N m] instead of 0
 * (a roll-damping loop); supercav_alloc_solve() is roll_d = 0.
/*@theta{*/
 *
 * Free model parameters: this build's model functions take theta[SUPERCAV_ALLOC_NTHETA]
 * (@THETA_DOC@), the vehicle the forces are computed for.
 * supercav_alloc_solve_theta() and supercav_alloc_solve_full() take it at run time;
 * every other entry point uses
 * SUPERCAV_ALLOC_THETA_NOMINAL (the model file's values).  The residual scales
 * SUPERCAV_ALLOC_SCALE stay those of the nominal vehicle (a normalisation).
/*}@theta*/
 *
 * Return value (supercav_alloc_status):
 *   SUPERCAV_ALLOC_CONVERGED      KKT conditions met, the roll equality holds within
 *                                 SUPERCAV_ALLOC_ROLL_TOL of the moment scale and the
 *                                 target is reached
 *   SUPERCAV_ALLOC_NOT_CONVERGED  the KKT tolerance was not met within the bounds on
 *                                 the work (info.flags says why), or the roll equality
 *                                 is not met within SUPERCAV_ALLOC_ROLL_TOL (flag
 *                                 ROLL_INFEASIBLE: e.g. absurd states whose roll moment
 *                                 the fins cannot cancel, or a roll_d beyond them); delta is
 *                                 the last iterate, its roll moment projected to zero
 *                                 where the free deflections allow
 *   SUPERCAV_ALLOC_CLIPPED        converged, but the target is not reachable within
 *                                 the bounds: delta is the best feasible fit, the roll
 *                                 equality within SUPERCAV_ALLOC_ROLL_TOL
 *   SUPERCAV_ALLOC_INVALID_INPUT  an input is NaN or infinite, or the model's forces
 *                                 are not finite (or beyond 1e100 of the scales) at
 *                                 these finite inputs (e.g. u = 0, u = 1e300): delta
 *                                 is delta_prev clipped to the bounds (0 where NaN or
 *                                 infinite)
 *
 * Scratch memory is the caller's supercav_alloc_workspace, of a size fixed at
 * compile time (sizeof, or supercav_alloc_workspace_size()); it needs no
 * initialisation and holds nothing between calls.
 */
#ifndef SUPERCAV_ALLOC_H
#define SUPERCAV_ALLOC_H

#ifdef __cplusplus
extern "C" {
#endif

#define SUPERCAV_ALLOC_NX 12
#define SUPERCAV_ALLOC_NTAU 4
#define SUPERCAV_ALLOC_NDELTA 6
#define SUPERCAV_ALLOC_MAX_ITER @MAX_ITER@
#define SUPERCAV_ALLOC_QP_MAX_ITER @QP_MAX_ITER@
/* active-set iterations of all QPs of one start (the bound on a call's work: 2 starts) */
#define SUPERCAV_ALLOC_QP_BUDGET @QP_BUDGET@
/* model evaluations of one start (line searches included) before it stops, WORK_LIMIT */
#define SUPERCAV_ALLOC_EVAL_BUDGET @EVAL_BUDGET@
#define SUPERCAV_ALLOC_LS_MAX @LS_MAX@
#define SUPERCAV_ALLOC_PROJ_STEPS 3
#define SUPERCAV_ALLOC_SHIFT_TRIES 8 /* QPs per iteration with a growing Hessian shift */
#define SUPERCAV_ALLOC_KKT_TOL @KKT_TOL@
#define SUPERCAV_ALLOC_REACH_TOL @REACH_TOL@
/* |roll - roll_d| / SUPERCAV_ALLOC_SCALE[1] of every CONVERGED or CLIPPED result is at most this */
#define SUPERCAV_ALLOC_ROLL_TOL @ROLL_TOL@
/*@theta{*/
/* free model parameters, in this order: @THETA_DOC@ */
#define SUPERCAV_ALLOC_NTHETA @NTHETA@
/*}@theta*/

/* info.flags bits: why a call ended as it did */
#define SUPERCAV_ALLOC_FLAG_NONFINITE_INPUT 1   /* NaN or inf in an input */
#define SUPERCAV_ALLOC_FLAG_MODEL_RANGE 2       /* model forces not finite / out of range */
#define SUPERCAV_ALLOC_FLAG_TARGET_SCALED 4     /* target > 1e6 scales away: pulled in along its direction */
#define SUPERCAV_ALLOC_FLAG_ITER_LIMIT 8        /* SQP iteration limit */
#define SUPERCAV_ALLOC_FLAG_LINE_SEARCH 16      /* no merit decrease along the QP step */
#define SUPERCAV_ALLOC_FLAG_QP_FAILED 32        /* QP Hessian not positive definite */
#define SUPERCAV_ALLOC_FLAG_ROLL_INFEASIBLE 64  /* roll equality not met within ROLL_TOL */
#define SUPERCAV_ALLOC_FLAG_BAD_LIMITS 128      /* run-time deflection limits not finite or not > 0 */
#define SUPERCAV_ALLOC_FLAG_WORK_LIMIT 256      /* QP_BUDGET or EVAL_BUDGET of a start spent */

/* SQP iterations per call of the real-time-iteration mode (options.rti = 1) */
#define SUPERCAV_ALLOC_RTI_ITER @RTI_ITER@

typedef enum {
  SUPERCAV_ALLOC_CONVERGED = 0,
  SUPERCAV_ALLOC_NOT_CONVERGED = 1,
  SUPERCAV_ALLOC_CLIPPED = 2,
  SUPERCAV_ALLOC_INVALID_INPUT = 3
} supercav_alloc_status;

/* Deflection limits [rad], in the order of delta. */
extern const double SUPERCAV_ALLOC_DELTA_MAX[SUPERCAV_ALLOC_NDELTA];
/* Residual scales (F, M, F, M) [N, N m, N, N m]; roll-moment scale = M. */
extern const double SUPERCAV_ALLOC_SCALE[SUPERCAV_ALLOC_NTAU];
/*@theta{*/
/* The free model parameters at the model file's values (the default theta). */
extern const double SUPERCAV_ALLOC_THETA_NOMINAL[SUPERCAV_ALLOC_NTHETA];
/*}@theta*/

typedef struct {
  double tau[SUPERCAV_ALLOC_NTAU];       /* achieved generalized forces */
  double residual[SUPERCAV_ALLOC_NTAU];  /* tau - tau_d */
  double roll;                           /* roll moment at delta [N m] */
  double stationarity;                   /* KKT stationarity (scaled) */
  double objective;
  double lam_g;                          /* multiplier of the roll equality */
  double lam_x[SUPERCAV_ALLOC_NDELTA];   /* bound multipliers (+ at the upper bound) */
  int iterations;                        /* SQP iterations (QP subproblems) used */
  int qp_iterations;                     /* active-set iterations, all QPs */
  int exact_hessian_steps;               /* QPs solved with the exact Hessian */
  int flags;                             /* SUPERCAV_ALLOC_FLAG_* bits */
  int starts;                            /* SQP solves (2: saturated, second start) */
  int evaluations;                       /* model evaluations (values, Jacobians, Hessians), all starts */
} supercav_alloc_info;

/* Options of supercav_alloc_solve_opt(); a NULL pointer means all defaults
 * (the converged mode with the model file's limits). */
typedef struct {
  /* run-time deflection limits [rad] (|delta_j| <= delta_max[j]; each finite
   * and > 0, else SUPERCAV_ALLOC_INVALID_INPUT with FLAG_BAD_LIMITS);
   * NULL: SUPERCAV_ALLOC_DELTA_MAX.  The regularisation is normalised by them. */
  const double* delta_max;
  /* SQP iteration bound of each start; 0 (or >= SUPERCAV_ALLOC_MAX_ITER):
   * SUPERCAV_ALLOC_MAX_ITER */
  int max_iter;
  /* 1: real-time iteration: warm-started from delta_prev (the previous
   * solution in a control loop), at most max_iter iterations (0:
   * SUPERCAV_ALLOC_RTI_ITER), no second start when saturated.  The status is
   * decided by the KKT conditions at the returned point: CONVERGED / CLIPPED
   * when they hold, NOT_CONVERGED (flag ITER_LIMIT) when the iterations ran
   * out first -- the returned deflections are then the last iterate, still
   * within the bounds with the roll equality projected. */
  int rti;
} supercav_alloc_options;

/* Caller-owned scratch: generated-function buffers and the solver's state. */
typedef struct {
  long long iw[@SZ_IW@ + 1];
  double w[@SZ_W@ + 1];
  const double* arg[@SZ_ARG@ + 1];
  double* res[@SZ_RES@ + 1];
  double x[SUPERCAV_ALLOC_NX], tau_d[SUPERCAV_ALLOC_NTAU], prev[SUPERCAV_ALLOC_NDELTA], roll_d;
  double d[SUPERCAV_ALLOC_NDELTA], dt[SUPERCAV_ALLOC_NDELTA], tau[SUPERCAV_ALLOC_NTAU], roll;
  double jtau[SUPERCAV_ALLOC_NTAU * SUPERCAV_ALLOC_NDELTA], groll[SUPERCAV_ALLOC_NDELTA];
  double jt_max; /* max |jtau| / scale of the last Jacobian evaluation (valid when it was in range) */
  double hess[5 * SUPERCAV_ALLOC_NDELTA * SUPERCAV_ALLOC_NDELTA];
  double f, g, a[SUPERCAV_ALLOC_NDELTA], grad[SUPERCAV_ALLOC_NDELTA];
  double H[SUPERCAV_ALLOC_NDELTA * SUPERCAV_ALLOC_NDELTA];
  double p[SUPERCAV_ALLOC_NDELTA], z[SUPERCAV_ALLOC_NDELTA], nu;
  int wset[SUPERCAV_ALLOC_NDELTA];
  double lim[SUPERCAV_ALLOC_NDELTA]; /* this call's deflection limits */
  int max_iter;                      /* this call's SQP iteration bound */
  double f_warm;                     /* this call's warm-start Gauss-Newton threshold (objective) */
  int evals;                         /* model evaluations of this start */
  double theta[SUPERCAV_ALLOC_NTHETA]; /* this call's free model parameters */ /*@theta*/
} supercav_alloc_workspace;

supercav_alloc_status supercav_alloc_solve(const double x[SUPERCAV_ALLOC_NX],
                                           const double tau_d[SUPERCAV_ALLOC_NTAU],
                                           const double delta_prev[SUPERCAV_ALLOC_NDELTA],
                                           double delta[SUPERCAV_ALLOC_NDELTA],
                                           supercav_alloc_info* info,
                                           supercav_alloc_workspace* ws);

supercav_alloc_status supercav_alloc_solve_roll(const double x[SUPERCAV_ALLOC_NX],
                                                const double tau_d[SUPERCAV_ALLOC_NTAU],
                                                double roll_d,
                                                const double delta_prev[SUPERCAV_ALLOC_NDELTA],
                                                double delta[SUPERCAV_ALLOC_NDELTA],
                                                supercav_alloc_info* info,
                                                supercav_alloc_workspace* ws);

/* Run-time limits, iteration bound, real-time mode (opt may be NULL:
 * supercav_alloc_solve_roll). */
supercav_alloc_status supercav_alloc_solve_opt(const double x[SUPERCAV_ALLOC_NX],
                                               const double tau_d[SUPERCAV_ALLOC_NTAU],
                                               double roll_d,
                                               const double delta_prev[SUPERCAV_ALLOC_NDELTA],
                                               const supercav_alloc_options* opt,
                                               double delta[SUPERCAV_ALLOC_NDELTA],
                                               supercav_alloc_info* info,
                                               supercav_alloc_workspace* ws);

/* The one solve entry point, of which every other one is a thin wrapper: the
 * inputs of supercav_alloc_solve_opt() and the free model parameters theta
 * of the vehicle the forces are computed for.
 * theta: NULL for SUPERCAV_ALLOC_THETA_NOMINAL, else SUPERCAV_ALLOC_NTHETA doubles /*@theta*/
 * (as in supercav_alloc_solve_theta() below). /*@theta*/
 * theta: this build has no free model parameters and does not read it (pass NULL). /*@nominal*/
 * A wrapper's answer is that of this function with the same inputs (theta and
 * opt NULL where the wrapper takes none), bit for bit. */
supercav_alloc_status supercav_alloc_solve_full(const double x[SUPERCAV_ALLOC_NX],
                                                const double tau_d[SUPERCAV_ALLOC_NTAU],
                                                double roll_d,
                                                const double delta_prev[SUPERCAV_ALLOC_NDELTA],
                                                const double* theta,
                                                const supercav_alloc_options* opt,
                                                double delta[SUPERCAV_ALLOC_NDELTA],
                                                supercav_alloc_info* info,
                                                supercav_alloc_workspace* ws);

/*@theta{*/
/* supercav_alloc_solve_opt() for the vehicle theta (SUPERCAV_ALLOC_NTHETA free model
 * parameters, see above; not NULL).  A NaN or infinite entry gives
 * SUPERCAV_ALLOC_INVALID_INPUT (flag NONFINITE_INPUT); the values are not
 * range-checked here (the caller's parameter checks apply). */
supercav_alloc_status supercav_alloc_solve_theta(const double x[SUPERCAV_ALLOC_NX],
                                                 const double tau_d[SUPERCAV_ALLOC_NTAU],
                                                 double roll_d,
                                                 const double delta_prev[SUPERCAV_ALLOC_NDELTA],
                                                 const double theta[SUPERCAV_ALLOC_NTHETA],
                                                 const supercav_alloc_options* opt,
                                                 double delta[SUPERCAV_ALLOC_NDELTA],
                                                 supercav_alloc_info* info,
                                                 supercav_alloc_workspace* ws);

/* SUPERCAV_ALLOC_NTHETA, for callers that load the library dynamically */
int supercav_alloc_theta_size(void);

/*}@theta*/
const char* supercav_alloc_status_name(supercav_alloc_status s);

/* sizeof(supercav_alloc_workspace), for callers that allocate it opaquely */
unsigned long supercav_alloc_workspace_size(void);

#ifdef __cplusplus
}
#endif
#endif /* SUPERCAV_ALLOC_H */
