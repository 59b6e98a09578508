function worst = example_replay(out_file)
% EXAMPLE_REPLAY  Drive the generated controller over the bundle's recorded run.
%
%   worst = example_replay()          print and return the largest |delta - recorded| [rad]
%   worst = example_replay(out_file)  also write every step's delta' z_next' status to
%                                     out_file, one row per step (%.17g)
%
% ctrl_cases.txt holds a fast-path closed-loop run of supercav_casadi (@SCENARIO@):
% per control step the time, the command, the measured state (the controller's input)
% and the deflections the loop applied. The controller starts from its z0 and is fed
% the recorded measured states; build it first (build_mex).
here = fileparts(mfilename('fullpath'));
addpath(here);
C = load(fullfile(here, 'ctrl_cases.txt'));
t = C(:, 1); command = C(:, 2); X = C(:, 3:14); D = C(:, 15:20);
n = numel(t);
z = supercav_controller('z0');
rows = zeros(n, 6 + numel(z) + 1);
worst = 0; rejected = 0;
for k = 1:n
  [delta, z, status] = supercav_controller(X(k, :), t(k), command(k), z);
  worst = max(worst, max(abs(delta - D(k, :)')));
  rejected = rejected + (status < 0 || status >= 3);
  rows(k, :) = [delta', z', status];
end
fprintf('example_replay: %d steps, max |delta - recorded| = %.3e rad, %d rejected samples\n', n, worst, rejected);
if nargin > 0
  fid = fopen(out_file, 'w');
  if fid < 0
    error('supercav:example_replay', 'cannot write %s', out_file);
  end
  fprintf(fid, [repmat('%.17g ', 1, size(rows, 2) - 1) '%.17g\n'], rows');
  fclose(fid);
end
end
