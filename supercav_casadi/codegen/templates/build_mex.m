function build_mex()
% BUILD_MEX  Compile @GATEWAY@ from this folder's C sources (run it in this folder's
% bundle; the MEX file is written here).
%
%   GNU Octave: mkoctfile --mex (tested by supercav_casadi's test suite).
%   MATLAB:     mex with a supported C compiler (gcc on Linux; NOT tested by supercav_casadi).
%
% The flags are those of the bundle's Makefile: C99, -O2, no fused multiply-add and no
% fast math (-ffp-contract=off -fno-fast-math), one rounding per operation, so the MEX
% function computes the numbers of the C library and of supercav_casadi's fast path.
here = fileparts(mfilename('fullpath'));
old = cd(here);
restore = onCleanup(@() cd(old));
sources = {@SOURCES@};
if exist('OCTAVE_VERSION', 'builtin')
  % mkoctfile reads the C flags from the environment
  old_flags = getenv('CFLAGS');
  setenv('CFLAGS', '@CFLAGS@');
  unset = onCleanup(@() setenv('CFLAGS', old_flags));
  [out, status] = mkoctfile('--mex', '-o', '@GATEWAY@', sources{:});
  if status ~= 0
    error('supercav:build_mex', 'mkoctfile failed:\n%s', out);
  end
else
  % MATLAB (untested here): the same flags added to the compiler's own
  mex('CFLAGS=$CFLAGS @CFLAGS@', '-output', '@GATEWAY@', sources{:});
end
end
