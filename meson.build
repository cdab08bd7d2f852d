project(
  'sphbench',
  'c', 'fortran',
  version: '0.1.0',
  license: 'MIT',
  meson_version: '>= 1.1.0',
  default_options: [
    'buildtype=release',
    'b_ndebug=if-release',
    'c_std=c11',
    'fortran_std=f2018',
    'b_lto=true',
  ],
)

fc = meson.get_compiler('fortran')
py = import('python').find_installation(pure: false)
py_dep = py.dependency()
openmp_dep = dependency('openmp')
hdf5_dep = dependency('hdf5', language: 'fortran')
# Only sphcore links MPI (OpenMPI from Debian: libopenmpi-dev, openmpi-bin).
mpi_dep = dependency('mpi', language: 'fortran')

# Optimise, but never with -ffast-math: the core checks for NaN and must give
# the same bits for any thread count.  -fno-trapping-math changes no value
# (the core enables no floating-point traps); it lets the compiler compute
# both sides of a selection, so that the branch-free pair loops vectorise.
fortran_args = fc.get_supported_arguments(
  '-O3', '-funroll-loops', '-fno-fast-math', '-ffp-contract=off', '-fno-trapping-math',
  '-fno-semantic-interposition', '-fno-tree-loop-distribute-patterns',
  '-Wall', '-Wno-compare-reals', '-Wno-maybe-uninitialized',
)
# The extension and sphcore are built where they run (scripts/setup), so by
# default for this CPU (1.13x on the 3D Sod step, bit for bit the same
# results: without fast-math the compiler may not reorder sums).
# `-Dnative=false` (e.g. `pip install -Csetup-args=-Dnative=false`) builds
# portable code.
if get_option('native')
  fortran_args += fc.get_supported_arguments('-march=native')
endif
# The one C kernel of the core (fortran/neighbour_scan.c), under the same
# rules; -fno-math-errno lets sqrt be the instruction (no value changes).
cc = meson.get_compiler('c')
core_c_args = cc.get_supported_arguments('-O3', '-fno-fast-math', '-ffp-contract=off',
                                         '-fno-math-errno')
if get_option('native')
  core_c_args += cc.get_supported_arguments('-march=native')
endif

# --- the core: one static library shared by the extension and sphcore ------
core_sources = files(
  'fortran/kinds.f90',
  'fortran/errors.f90',
  'fortran/exact_sum.f90',
  'fortran/kernels.f90',
  'fortran/softening_tables.f90',
  'fortran/softening.f90',
  'fortran/metric.f90',
  'fortran/config.f90',
  'fortran/eos.f90',
  'fortran/neighbour_scan.c',
  'fortran/neighbours.f90',
  'fortran/gravity_tree.f90',
  'fortran/gravity_let.f90',
  'fortran/point_masses.f90',
  'fortran/density.f90',
  'fortran/hydro.f90',
  'fortran/gradients.f90',
  'fortran/step.f90',
  'fortran/sr_primitives.f90',
  'fortran/gr_primitives.f90',
  'fortran/sr_hydro.f90',
  'fortran/sr_step.f90',
  'fortran/threads.f90',
  'fortran/driver.f90',
  'fortran/ordering.f90',
  'fortran/api.f90',
)
core_lib = static_library(
  'sphcore_core',
  core_sources,
  fortran_args: fortran_args,
  c_args: core_c_args,
  dependencies: openmp_dep,
  pic: true,
)

# --- the f2py extension, as SciPy builds it ---------------------------------
incdir_numpy = run_command(py,
  ['-c', 'import numpy; print(numpy.get_include())'], check: true).stdout().strip()
incdir_f2py = run_command(py,
  ['-c', 'import numpy.f2py; print(numpy.f2py.get_include())'], check: true).stdout().strip()
# As compile arguments rather than include_directories(): the virtual
# environment holding numpy may live inside the source tree.
numpy_dep = declare_dependency(compile_args: ['-I' + incdir_numpy, '-I' + incdir_f2py])

# For a Fortran module f2py writes exactly these two files.
core_wrappers = custom_target(
  'core_wrappers',
  input: 'fortran/api.f90',
  output: ['_coremodule.c', '_core-f2pywrappers2.f90'],
  command: [py, '-m', 'numpy.f2py', '@INPUT@', '-m', '_core', '--lower',
            '--build-dir', '@OUTDIR@'],
)

fortranobject_lib = static_library(
  'fortranobject',
  incdir_f2py / 'fortranobject.c',
  dependencies: [py_dep, numpy_dep],
  gnu_symbol_visibility: 'hidden',
  pic: true,
)

py.extension_module(
  '_core',
  core_wrappers,
  link_with: [core_lib, fortranobject_lib],
  dependencies: [py_dep, numpy_dep, openmp_dep],
  fortran_args: fortran_args,
  link_language: 'fortran',
  install: true,
  subdir: 'sphbench',
)

# --- the Python package -----------------------------------------------------
install_subdir('sphbench', install_dir: py.get_install_dir(),
               exclude_directories: ['__pycache__'])
install_subdir('cases', install_dir: py.get_install_dir() / 'sphbench')


# --- sphcore: the standalone production executable ---------------------------
# -fno-backtrace: an input error ends with a message and exit status 2, not a
# run-time backtrace (gfortran prints one on ERROR STOP by default).
executable('sphcore',
  files('fortran/io_hdf5.f90', 'fortran/mpi_columns.f90', 'fortran/gravity_mpi.f90',
        'fortran/mpi_domain.f90',
        'fortran/sphcore.f90'),
  link_with: core_lib,
  dependencies: [openmp_dep, hdf5_dep, mpi_dep],
  fortran_args: fortran_args + fc.get_supported_arguments('-fno-backtrace'),
  link_language: 'fortran',
  install: true,
)
