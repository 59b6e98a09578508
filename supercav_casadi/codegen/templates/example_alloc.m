function worst = example_alloc(out_file)
% EXAMPLE_ALLOC  Solve the bundle's reference cases with the generated allocator.
%
%   worst = example_alloc()          print and return the largest |delta - Ipopt's| [rad]
%   worst = example_alloc(out_file)  also write every case's delta' status to out_file (%.17g)
%
% alloc_cases.txt: random reachable targets (state, tau_d, delta_prev) and Ipopt's
% solutions, from supercav_casadi. Build the MEX function first (build_mex).
here = fileparts(mfilename('fullpath'));
addpath(here);
C = load(fullfile(here, 'alloc_cases.txt'));
n = size(C, 1);
rows = zeros(n, 7);
worst = 0;
for k = 1:n
  [delta, status] = supercav_allocator(C(k, 1:12), C(k, 13:16), C(k, 17:22));
  worst = max(worst, max(abs(delta - C(k, 23:28)')));
  rows(k, :) = [delta', status];
end
fprintf('example_alloc: %d cases, max |delta - Ipopt| = %.3e rad\n', n, worst);
if nargin > 0
  fid = fopen(out_file, 'w');
  if fid < 0
    error('supercav:example_alloc', 'cannot write %s', out_file);
  end
  fprintf(fid, '%.17g %.17g %.17g %.17g %.17g %.17g %.17g\n', rows');
  fclose(fid);
end
end
