function varargout = supercav_allocator(varargin)
% SUPERCAV_ALLOCATOR  The generated control allocator of the supercavitating vehicle.
%
%   [delta, status, info] = supercav_allocator(x, tau_d, delta_prev)
%   [delta, status, info] = supercav_allocator(x, tau_d, delta_prev, roll_d)
%   [delta, status, info] = supercav_allocator(x, tau_d, delta_prev, roll_d, opts)
%   delta_max = supercav_allocator('delta_max')
%
% Solves min sum_i w_i ((tau_i - tau_d,i)/s_i)^2 + mu sum_j ((delta_j - delta_prev,j)/delta_max,j)^2
% subject to the fins' roll moment = roll_d (Yang, Lu & Xu 2023, eq. 59: roll_d = 0)
% and |delta_j| <= delta_max,j, with the bundle's bounded SQP solver
% (supercav_alloc_solve_full in supercav_alloc.h). A pure function: nothing is kept
% between calls. Calls the MEX function supercav_alloc_mex (build_mex.m).
%
% Inputs
%   x           12 doubles  state x_E y_E z_E phi psi theta u v w p q r (SI, rad)
%   tau_d       4 doubles   desired F_h [N], M_h [N m], F_L [N], M_L [N m]
%   delta_prev  6 doubles   previous deflections [rad] (warm start, regularisation)
%   roll_d      scalar      desired roll moment of the fins [N m] (default 0)
%   opts        struct, any of: delta_max (6 run-time limits [rad]), max_iter (SQP
%               iterations; 0: the build's), rti (1: real-time iteration), and p_free
%               for a build with free model parameters; an unknown field is an error
% Outputs
%   delta       6 x 1   deflections delta_psi delta_theta delta_r1 delta_r2 delta_e3 delta_e4 [rad],
%                       always within the limits
%   status      scalar  0 converged, 1 not converged, 2 clipped (target not reachable:
%                       best feasible fit), 3 invalid input
%   info        struct  tau, residual (4 x 1), roll [N m], stationarity, objective, lam_g,
%                       lam_x (6 x 1), iterations, qp_iterations, exact_hessian_steps,
%                       flags (SUPERCAV_ALLOC_FLAG_* bits), starts, evaluations, status_name
%
% A wrong type or size is an error naming the argument (identifier
% supercav:alloc:<argument>). Example: example_alloc.m.
varargout = cell(1, max(nargout, 1));
[varargout{:}] = supercav_alloc_mex(varargin{:});
end
