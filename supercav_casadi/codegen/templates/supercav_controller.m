function varargout = supercav_controller(varargin)
% SUPERCAV_CONTROLLER  One control step of the generated supercavitating-vehicle controller.
%
%   [delta, z_next, status] = supercav_controller(x_meas, t, command, z)
%   z0   = supercav_controller('z0')
%   info = supercav_controller('info')
%
% The whole controller of supercav_casadi (guidance, sliding-mode / RBFNN laws and
% their adaptation, the mid-interval prediction, the bounded allocator of
% Yang, Lu & Xu 2023, eqs. 58-59) as one pure function: the controller's state z is
% passed in and returned, nothing is kept between calls (Simulink: a unit delay on z).
% Built for @SCENARIO@. Calls the MEX function supercav_controller_mex (build_mex.m).
%
% Inputs
%   x_meas   12 doubles  measured state x_E y_E z_E phi psi theta u v w p q r
%                        [m m m rad rad rad m/s m/s m/s rad/s rad/s rad/s]
%   t        scalar      time since the start of the run [s]
%   command  scalar      commanded yaw rate [rad/s] (yaw-rate guidance; LOS ignores it)
%   z        @NZ@ doubles  the controller state after the previous call;
%                        supercav_controller('z0') at the first call
% Outputs
%   delta    6 x 1       deflections delta_psi delta_theta delta_r1 delta_r2 delta_e3 delta_e4 [rad]
%   z_next   @NZ@ x 1      the state for the next call
%   status   scalar      0 converged, 1 not converged, 2 clipped (best feasible fit),
%                        3 invalid input, 4 non-finite input, -1 evaluation failed;
%                        for 3, 4 and -1 the sample is rejected: z_next = z and delta
%                        holds the last applied deflections
% Layout of z (1-based, blocks in order):
@BLOCK_DOC@
%
% A wrong type or size is an error naming the argument (identifier
% supercav:controller:<argument>). Example: example_replay.m.
varargout = cell(1, max(nargout, 1));
[varargout{:}] = supercav_controller_mex(varargin{:});
end
