!> sphcore: the standalone production executable of the SPH core.
!>
!>   sphcore PARAMFILE
!>
!> PARAMFILE holds one Fortran namelist group `&sphcore ... /` (keys below;
!> unset keys take the defaults of `Options` in sphbench/core.py).  sphcore
!> reads the initial conditions from `ic_file` (SWIFT/GADGET HDF5 layout, as
!> sphbench/snapshot.py writes it), evolves them from the file's Header/Time
!> to `t_end` exactly as `Simulation.run` in sphbench/core.py does (the
!> output times of `snapshot_interval` as its `stop_times`), so that both
!> give the same particle data bit for bit, writes numbered snapshots at
!> set times and/or every so many steps, logs the conserved quantities and
!> the time steps, and writes the final state to `output_file`.  Every
!> snapshot holds the whole state: `restart = .true.` with a snapshot as
!> `ic_file` continues the run as if it had never stopped.  With
!> physics = 'special-relativistic' the steps are those of sph_sr_step and
!> the snapshots also hold the evolved S and epsilon.
!>
!> Exit status: 0 on success, 1 when the run fails (time-step collapse,
!> unphysical state, output not writable ...), 2 on a usage or input error
!> (bad parameter file, unreadable initial conditions, invalid options).

!> Parameter file of sphcore: the run parameters, their defaults, the
!> namelist reader and the translation into core options.  Like the core,
!> these routines return a status and a message; only the program stops.
module sphcore_setup
  use, intrinsic :: iso_fortran_env, only: iostat_end
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  use sph_kinds, only: dp
  use sph_errors, only: SPH_OK, SPH_ERR_INPUT, set_error
  use sph_kernels, only: KERNEL_M4, KERNEL_M5, KERNEL_M6, KERNEL_WENDLAND_C2, &
                         KERNEL_WENDLAND_C4, KERNEL_WENDLAND_C6
  use sph_config, only: sph_options_t, FORM_VARIATIONAL, FORM_VANILLA, AV_SWITCH_NONE, &
                        AV_SWITCH_MORRIS_MONAGHAN, AV_SWITCH_CULLEN_DEHNEN, AV_SWITCH_ENTROPY, &
                        AV_SWITCH_ENTROPY_NOISE, AV_SWITCH_ROSSWOG2020, COND_SWITCH_NONE, &
                        COND_SWITCH_PRICE, COND_SIGNAL_PRICE, COND_SIGNAL_LINEAR, &
                        COND_SIGNAL_VELOCITY, COND_SIGNAL_APPROACH_LINEAR, &
                        BOUNDARY_OPEN, BOUNDARY_PERIODIC, BOUNDARY_MIRROR, &
                        GRADIENT_KERNEL, GRADIENT_MATRIX, VOLUME_MASS, VOLUME_PRESSURE, &
                        RECONSTRUCTION_NONE, RECONSTRUCTION_VAN_LEER, PHYSICS_NEWTONIAN, &
                        PHYSICS_SPECIAL_RELATIVISTIC, PHYSICS_GENERAL_RELATIVISTIC, &
                        SR_DISSIPATION_PRESSURE, SR_DISSIPATION_JUMP, &
                        ENERGY_VARIABLE_ENERGY, ENERGY_VARIABLE_ENTROPY, &
                        SELF_GRAVITY_NONE, SELF_GRAVITY_TREE, SOFTENING_KERNEL, SOFTENING_FIXED, &
                        POTENTIAL_NONE, POTENTIAL_POINT_MASS, POTENTIAL_PACZYNSKI_WIITA
  use sph_metric, only: METRIC_MINKOWSKI, METRIC_SCHWARZSCHILD, METRIC_KERR, METRIC_MOVING_FRAME
  use sph_io_hdf5, only: snapshot_params_t, param_add
  implicit none
  private

  integer, parameter, public :: NAME_LEN = 32, PATH_LEN = 1024

  !> Everything a parameter file sets; the defaults are those of
  !> `Options` and `Simulation.run` in sphbench/core.py.
  type, public :: run_parameters_t
    character(len=PATH_LEN) :: ic_file = ''        !< initial conditions (required)
    character(len=PATH_LEN) :: output_file = ''    !< final snapshot (required)
    real(dp) :: t_end = -1.0_dp                    !< end time (required, > 0)
    integer :: ndim = 1
    character(len=NAME_LEN) :: kernel = 'M4'
    real(dp) :: eta = 1.2_dp
    real(dp) :: h_tolerance = 1.0e-8_dp
    integer :: h_max_iterations = 100
    real(dp) :: gamma = 5.0_dp/3.0_dp
    character(len=NAME_LEN) :: formulation = 'variational'
    real(dp) :: alpha = 1.0_dp                     !< constant alpha, or initial with a switch
    real(dp) :: alpha_min = 0.1_dp
    real(dp) :: alpha_max = 1.0_dp
    real(dp) :: beta = 2.0_dp
    character(len=NAME_LEN) :: av_switch = 'none'
    real(dp) :: av_decay = 0.1_dp
    real(dp) :: alpha_u = 1.0_dp
    character(len=NAME_LEN) :: cond_switch = 'none'
    character(len=NAME_LEN) :: cond_signal = 'price2008'
    real(dp) :: courant = 0.3_dp
    real(dp) :: force_factor = 0.25_dp
    real(dp) :: dt_min = 1.0e-12_dp
    character(len=NAME_LEN) :: boundary(3) = 'open'
    real(dp) :: lower(3) = 0.0_dp
    real(dp) :: upper(3) = 1.0_dp
    real(dp) :: gravity(3) = 0.0_dp
    character(len=NAME_LEN) :: gradient = 'kernel'
    character(len=NAME_LEN) :: volume = 'mass'
    real(dp) :: volume_exponent = 0.05_dp
    character(len=NAME_LEN) :: reconstruction = 'none'
    !> 'newtonian' (sph_step) or 'special-relativistic' (sph_sr_step).
    character(len=NAME_LEN) :: physics = 'newtonian'
    character(len=NAME_LEN) :: sr_dissipation = 'pressure'
    character(len=NAME_LEN) :: energy_variable = 'energy'      !< GR gas: 'energy' or 'entropy'
    ! Gravity (sph_gravity_tree, sph_point_masses); sinks come from PartType5.
    character(len=NAME_LEN) :: self_gravity = 'none'           !< 'none' or 'tree'
    real(dp) :: gravitational_constant = 1.0_dp
    real(dp) :: opening_angle = 0.5_dp
    character(len=NAME_LEN) :: softening = 'kernel'            !< 'kernel' or 'fixed'
    real(dp) :: softening_length = 0.0_dp
    real(dp) :: free_fall_factor = 0.1_dp
    real(dp) :: orbit_factor = 0.02_dp
    character(len=NAME_LEN) :: external_potential = 'none'     !< 'point-mass', 'paczynski-wiita'
    real(dp) :: potential_mass = 1.0_dp
    real(dp) :: potential_centre(3) = 0.0_dp
    real(dp) :: schwarzschild_radius = 0.0_dp
    real(dp) :: pairs_per_thread = 1.0e4_dp
    character(len=NAME_LEN) :: metric = 'minkowski'
    real(dp) :: black_hole_mass = 1.0_dp
    real(dp) :: black_hole_spin = 0.0_dp
    logical :: test_particles = .false.
    real(dp) :: accretion_radius = 0.0_dp
    real(dp) :: frame_velocity(3) = 0.0_dp
    integer :: max_steps = 10000000
    integer :: log_every = 100                     !< steps between log lines (0: none)
    character(len=PATH_LEN) :: log_file = ''       !< CSV log of conserved quantities ('': none)
    real(dp) :: snapshot_interval = 0.0_dp         !< snapshots at t = k * interval (0: none)
    integer :: snapshot_every_steps = 0            !< and/or every so many steps (0: none)
    character(len=PATH_LEN) :: snapshot_prefix = 'snapshot' !< files PREFIX_NNNN.hdf5
    logical :: restart = .false.                   !< continue the run saved in ic_file
    !> Steps between reorderings of the particle arrays into Morton order,
    !> for cache locality once the particles have mixed (0: never).  No
    !> result depends on it, only the speed and the order of the rows of
    !> the snapshots (ParticleIDs say which particle is which).
    integer :: reorder_every = 0
    !> MPI: new key ranges once the slowest rank's step time since the last
    !> balancing reaches this multiple of the mean (>= 1; at most every 10
    !> steps).  No result depends on it, only the speed.
    real(dp) :: balance_threshold = 1.2_dp
    !> Time-symmetric steps: fixed-point iterations of dt = (tau(start) +
    !> tau(end)) / 2, each a trial step (Hut, Makino & McMillan 1995; 0: none).
    integer :: symmetric_steps = 0
  end type run_parameters_t

  public :: read_parameters, make_options, output_parameters, run_signature, &
            signature_changes

contains

  !> Read the &sphcore namelist group of `path` into `p`.  A bad key or
  !> value gives a message naming it (the namelist iomsg, or the first line
  !> that does not read on its own when the run-time library reports only
  !> an end of file).
  subroutine read_parameters(path, p, status, message)
    character(len=*), intent(in) :: path
    type(run_parameters_t), intent(out) :: p
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    character(len=PATH_LEN) :: ic_file, output_file
    real(dp) :: t_end, eta, h_tolerance, gamma, alpha, alpha_min, alpha_max, beta
    real(dp) :: av_decay, alpha_u, courant, force_factor, dt_min, lower(3), upper(3), gravity(3)
    real(dp) :: volume_exponent
    integer :: ndim, h_max_iterations, max_steps, log_every, snapshot_every_steps, reorder_every
    character(len=NAME_LEN) :: kernel, formulation, av_switch, cond_switch, boundary(3)
    character(len=NAME_LEN) :: gradient, volume, reconstruction, physics, sr_dissipation
    character(len=NAME_LEN) :: energy_variable
    character(len=NAME_LEN) :: cond_signal, self_gravity, softening, external_potential
    real(dp) :: gravitational_constant, opening_angle, softening_length, free_fall_factor
    real(dp) :: orbit_factor, potential_mass, potential_centre(3), schwarzschild_radius
    real(dp) :: pairs_per_thread, black_hole_mass, black_hole_spin, accretion_radius
    real(dp) :: frame_velocity(3)
    character(len=NAME_LEN) :: metric
    logical :: test_particles
    character(len=PATH_LEN) :: log_file, snapshot_prefix
    real(dp) :: snapshot_interval, balance_threshold
    integer :: symmetric_steps
    logical :: restart
    namelist /sphcore/ ic_file, output_file, t_end, ndim, kernel, eta, h_tolerance, &
      h_max_iterations, gamma, formulation, alpha, alpha_min, alpha_max, beta, av_switch, &
      av_decay, alpha_u, cond_switch, courant, force_factor, dt_min, boundary, lower, upper, &
      gravity, gradient, volume, volume_exponent, reconstruction, max_steps, log_every, &
      log_file, snapshot_interval, snapshot_every_steps, snapshot_prefix, restart, physics, &
      reorder_every, &
      sr_dissipation, cond_signal, self_gravity, gravitational_constant, opening_angle, &
      softening, softening_length, free_fall_factor, orbit_factor, external_potential, &
      potential_mass, potential_centre, schwarzschild_radius, pairs_per_thread, metric, &
      black_hole_mass, black_hole_spin, test_particles, accretion_radius, frame_velocity, &
      energy_variable, balance_threshold, symmetric_steps
    character(len=512) :: iomsg
    integer :: unit, ios

    status = SPH_OK
    message = ''
    ic_file = p%ic_file
    output_file = p%output_file
    t_end = p%t_end
    ndim = p%ndim
    kernel = p%kernel
    eta = p%eta
    h_tolerance = p%h_tolerance
    h_max_iterations = p%h_max_iterations
    gamma = p%gamma
    formulation = p%formulation
    alpha = p%alpha
    alpha_min = p%alpha_min
    alpha_max = p%alpha_max
    beta = p%beta
    av_switch = p%av_switch
    av_decay = p%av_decay
    alpha_u = p%alpha_u
    cond_switch = p%cond_switch
    courant = p%courant
    force_factor = p%force_factor
    dt_min = p%dt_min
    boundary = p%boundary
    lower = p%lower
    upper = p%upper
    gravity = p%gravity
    gradient = p%gradient
    volume = p%volume
    volume_exponent = p%volume_exponent
    reconstruction = p%reconstruction
    physics = p%physics
    sr_dissipation = p%sr_dissipation
    energy_variable = p%energy_variable
    cond_signal = p%cond_signal
    self_gravity = p%self_gravity
    gravitational_constant = p%gravitational_constant
    opening_angle = p%opening_angle
    softening = p%softening
    softening_length = p%softening_length
    free_fall_factor = p%free_fall_factor
    orbit_factor = p%orbit_factor
    external_potential = p%external_potential
    potential_mass = p%potential_mass
    potential_centre = p%potential_centre
    schwarzschild_radius = p%schwarzschild_radius
    pairs_per_thread = p%pairs_per_thread
    metric = p%metric
    black_hole_mass = p%black_hole_mass
    black_hole_spin = p%black_hole_spin
    test_particles = p%test_particles
    accretion_radius = p%accretion_radius
    frame_velocity = p%frame_velocity
    max_steps = p%max_steps
    log_every = p%log_every
    log_file = p%log_file
    snapshot_interval = p%snapshot_interval
    snapshot_every_steps = p%snapshot_every_steps
    reorder_every = p%reorder_every
    balance_threshold = p%balance_threshold
    symmetric_steps = p%symmetric_steps
    snapshot_prefix = p%snapshot_prefix
    restart = p%restart

    open (newunit=unit, file=path, status='old', action='read', iostat=ios, iomsg=iomsg)
    if (ios /= 0) then
      call set_error(status, message, SPH_ERR_INPUT, 'cannot open the parameter file '// &
                     path//': '//trim(iomsg))
      return
    end if
    read (unit, nml=sphcore, iostat=ios, iomsg=iomsg)
    close (unit)
    if (ios == iostat_end) then
      call diagnose_namelist(path, status, message)
      return
    else if (ios /= 0) then
      call set_error(status, message, SPH_ERR_INPUT, 'error in parameter file '//path// &
                     ': '//trim(iomsg))
      return
    end if

    p%ic_file = ic_file
    p%output_file = output_file
    p%t_end = t_end
    p%ndim = ndim
    p%kernel = adjustl(kernel)
    p%eta = eta
    p%h_tolerance = h_tolerance
    p%h_max_iterations = h_max_iterations
    p%gamma = gamma
    p%formulation = adjustl(formulation)
    p%alpha = alpha
    p%alpha_min = alpha_min
    p%alpha_max = alpha_max
    p%beta = beta
    p%av_switch = adjustl(av_switch)
    p%av_decay = av_decay
    p%alpha_u = alpha_u
    p%cond_switch = adjustl(cond_switch)
    p%courant = courant
    p%force_factor = force_factor
    p%dt_min = dt_min
    p%boundary = adjustl(boundary)
    p%lower = lower
    p%upper = upper
    p%gravity = gravity
    p%gradient = adjustl(gradient)
    p%volume = adjustl(volume)
    p%volume_exponent = volume_exponent
    p%reconstruction = adjustl(reconstruction)
    p%physics = adjustl(physics)
    p%sr_dissipation = adjustl(sr_dissipation)
    p%energy_variable = adjustl(energy_variable)
    p%cond_signal = adjustl(cond_signal)
    p%self_gravity = adjustl(self_gravity)
    p%gravitational_constant = gravitational_constant
    p%opening_angle = opening_angle
    p%softening = adjustl(softening)
    p%softening_length = softening_length
    p%free_fall_factor = free_fall_factor
    p%orbit_factor = orbit_factor
    p%external_potential = adjustl(external_potential)
    p%potential_mass = potential_mass
    p%potential_centre = potential_centre
    p%schwarzschild_radius = schwarzschild_radius
    p%pairs_per_thread = pairs_per_thread
    p%metric = adjustl(metric)
    p%black_hole_mass = black_hole_mass
    p%black_hole_spin = black_hole_spin
    p%test_particles = test_particles
    p%accretion_radius = accretion_radius
    p%frame_velocity = frame_velocity
    p%max_steps = max_steps
    p%log_every = log_every
    p%log_file = adjustl(log_file)
    p%snapshot_interval = snapshot_interval
    p%snapshot_every_steps = snapshot_every_steps
    p%reorder_every = reorder_every
    p%balance_threshold = balance_threshold
    p%symmetric_steps = symmetric_steps
    p%snapshot_prefix = adjustl(snapshot_prefix)
    p%restart = restart

    if (len_trim(p%ic_file) == 0) then
      call set_error(status, message, SPH_ERR_INPUT, path//': ic_file is not set')
    else if (len_trim(p%output_file) == 0) then
      call set_error(status, message, SPH_ERR_INPUT, path//': output_file is not set')
    else if (.not. (ieee_is_finite(p%t_end) .and. p%t_end > 0.0_dp)) then
      call set_error(status, message, SPH_ERR_INPUT, path//': t_end must be set and positive')
    else if (p%max_steps < 1) then
      call set_error(status, message, SPH_ERR_INPUT, path//': max_steps must be >= 1')
    else if (p%log_every < 0) then
      call set_error(status, message, SPH_ERR_INPUT, path//': log_every must be >= 0')
    else if (.not. (ieee_is_finite(p%snapshot_interval) .and. p%snapshot_interval >= 0.0_dp)) then
      call set_error(status, message, SPH_ERR_INPUT, path// &
                     ': snapshot_interval must be >= 0 (0: no snapshots at set times)')
    else if (p%snapshot_every_steps < 0) then
      call set_error(status, message, SPH_ERR_INPUT, path// &
                     ': snapshot_every_steps must be >= 0 (0: no snapshots every N steps)')
    else if (p%reorder_every < 0) then
      call set_error(status, message, SPH_ERR_INPUT, path// &
                     ': reorder_every must be >= 0 (0: never reorder the particles)')
    else if (.not. (ieee_is_finite(p%balance_threshold) .and. p%balance_threshold >= 1.0_dp)) then
      call set_error(status, message, SPH_ERR_INPUT, path// &
                     ': balance_threshold must be >= 1 (the slowest over the mean step time)')
    else if (p%symmetric_steps < 0) then
      call set_error(status, message, SPH_ERR_INPUT, path// &
                     ': symmetric_steps must be >= 0 (iterations of the time-symmetric step)')
    else if (len_trim(p%snapshot_prefix) == 0 .and. (p%snapshot_interval > 0.0_dp .or. &
                                                     p%snapshot_every_steps > 0)) then
      call set_error(status, message, SPH_ERR_INPUT, path//': snapshot_prefix is empty')
    end if

  contains

    !> The whole-file read hit the end of the file: either there is no
    !> &sphcore group, or gfortran met a malformed value (it then reports
    !> only the end of file).  Find the first line of the group that does
    !> not read on its own.
    subroutine diagnose_namelist(path, status, message)
      character(len=*), intent(in) :: path
      integer, intent(out) :: status
      character(len=*), intent(out) :: message
      character(len=1024) :: line, body
      character(len=1040) :: single
      character(len=16) :: number
      character(len=NAME_LEN) :: key
      integer :: unit, ios, ios_line, line_number
      logical :: in_group

      status = SPH_OK
      message = ''
      in_group = .false.
      line_number = 0
      open (newunit=unit, file=path, status='old', action='read', iostat=ios)
      do while (ios == 0)
        read (unit, '(a)', iostat=ios) line
        if (ios /= 0) exit
        line_number = line_number + 1
        body = adjustl(line)
        if (.not. in_group) then
          if (.not. starts_with_group(body)) cycle
          in_group = .true.
          body = adjustl(body(len('&sphcore') + 1:))
        end if
        if (len_trim(body) == 0) cycle
        single = '&sphcore '//trim(body)//' /'
        read (single, nml=sphcore, iostat=ios_line, iomsg=iomsg)
        if (ios_line /= 0) then
          write (number, '(i0)') line_number
          key = leading_key(body)
          if (is_key(key) .and. index(lower_case(iomsg), trim(key)) == 0) then
            ! gfortran took the bad value for the next object name.
            iomsg = 'malformed value for '//trim(key)
          else if (ios_line == iostat_end) then
            iomsg = 'malformed value'
          end if
          call set_error(status, message, SPH_ERR_INPUT, 'error in parameter file '//path// &
                         ', line '//trim(number)//' ('//trim(body)//'): '//trim(iomsg))
          close (unit)
          return
        end if
      end do
      close (unit)
      if (.not. in_group) then
        call set_error(status, message, SPH_ERR_INPUT, 'no &sphcore namelist group in '// &
                       'parameter file '//path//" (expected: &sphcore key = value ... /)")
      else
        call set_error(status, message, SPH_ERR_INPUT, 'error in parameter file '//path// &
                       ": the &sphcore group is not closed by '/' or a value is malformed")
      end if
    end subroutine diagnose_namelist

    !> The lower-case name before the first '=' (without a subscript).
    function leading_key(text) result(key)
      character(len=*), intent(in) :: text
      character(len=NAME_LEN) :: key
      integer :: equals, paren
      key = ''
      equals = index(text, '=')
      if (equals <= 1) return
      key = lower_case(adjustl(text(1:equals - 1)))
      paren = index(key, '(')
      if (paren > 0) key = key(1:paren - 1)
    end function leading_key

    logical function is_key(name)
      character(len=*), intent(in) :: name
      character(len=24), parameter :: keys(61) = [character(len=24) :: &
        'ic_file', 'output_file', 't_end', 'ndim', 'kernel', 'eta', 'h_tolerance', &
        'h_max_iterations', 'gamma', 'formulation', 'alpha', 'alpha_min', 'alpha_max', &
        'beta', 'av_switch', 'av_decay', 'alpha_u', 'cond_switch', 'courant', &
        'force_factor', 'dt_min', 'boundary', 'lower', 'upper', 'gravity', 'gradient', &
        'volume', 'volume_exponent', 'reconstruction', 'max_steps', 'log_every', &
        'log_file', 'snapshot_interval', 'snapshot_every_steps', 'snapshot_prefix', &
        'restart', 'physics', 'sr_dissipation', 'cond_signal', 'reorder_every', &
        'self_gravity', 'gravitational_constant', 'opening_angle', 'softening', &
        'softening_length', 'free_fall_factor', 'orbit_factor', 'external_potential', &
        'potential_mass', 'potential_centre', 'schwarzschild_radius', 'pairs_per_thread', &
        'metric', 'black_hole_mass', 'black_hole_spin', 'test_particles', 'accretion_radius', &
        'frame_velocity', 'energy_variable', 'balance_threshold', 'symmetric_steps']
      is_key = len_trim(name) > 0 .and. any(keys == name)
    end function is_key

    logical function starts_with_group(text)
      character(len=*), intent(in) :: text
      character(len=8) :: head
      head = lower_case(text(1:min(len(text), 8)))
      starts_with_group = head == '&sphcore' .or. head(1:8) == '$sphcore'
      if (starts_with_group .and. len(text) > 8) &
        starts_with_group = text(9:9) == ' ' .or. text(9:9) == '/' .or. text(9:9) == achar(9)
    end function starts_with_group

    pure function lower_case(text) result(lower)
      character(len=*), intent(in) :: text
      character(len=len(text)) :: lower
      integer :: k, code
      lower = text
      do k = 1, len(text)
        code = iachar(text(k:k))
        if (code >= iachar('A') .and. code <= iachar('Z')) lower(k:k) = achar(code + 32)
      end do
    end function lower_case

  end subroutine read_parameters

  !> Core options from the parameter names, as Options.configure does.
  subroutine make_options(p, o, status, message)
    type(run_parameters_t), intent(in) :: p
    type(sph_options_t), intent(out) :: o
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: axis

    status = SPH_OK
    message = ''
    o%ndim = p%ndim
    o%eta = p%eta
    o%h_tolerance = p%h_tolerance
    o%h_max_iterations = p%h_max_iterations
    o%gamma = p%gamma
    o%alpha_min = p%alpha_min
    o%alpha_max = p%alpha_max
    o%beta = p%beta
    o%av_decay = p%av_decay
    o%alpha_u = p%alpha_u
    o%courant = p%courant
    o%force_factor = p%force_factor
    o%dt_min = p%dt_min
    o%lower = p%lower
    o%upper = p%upper
    o%gravity = p%gravity
    o%volume_exponent = p%volume_exponent
    o%gravitational_constant = p%gravitational_constant
    o%opening_angle = p%opening_angle
    o%softening_length = p%softening_length
    o%free_fall_factor = p%free_fall_factor
    o%orbit_factor = p%orbit_factor
    o%potential_mass = p%potential_mass
    o%potential_centre = p%potential_centre
    o%schwarzschild_radius = p%schwarzschild_radius
    o%pairs_per_thread = p%pairs_per_thread
    o%black_hole_mass = p%black_hole_mass
    o%black_hole_spin = p%black_hole_spin
    o%test_particles = p%test_particles
    o%frame_velocity = p%frame_velocity
    o%accretion_radius = p%accretion_radius
    call choose('metric', p%metric, [character(len=24) :: 'minkowski', 'schwarzschild', 'kerr', &
                                     'moving-frame'], &
                [METRIC_MINKOWSKI, METRIC_SCHWARZSCHILD, METRIC_KERR, METRIC_MOVING_FRAME], o%metric)
    if (status == SPH_OK .and. .not. (ieee_is_finite(p%accretion_radius) .and. &
                                      p%accretion_radius >= 0.0_dp)) &
      call set_error(status, message, SPH_ERR_INPUT, 'accretion_radius must be >= 0')
    if (status == SPH_OK .and. p%accretion_radius > 0.0_dp .and. &
        p%physics /= 'general-relativistic') &
      call set_error(status, message, SPH_ERR_INPUT, 'accretion_radius needs physics = '// &
                     "'general-relativistic' (Newtonian runs accrete onto sinks)")
    call choose('self_gravity', p%self_gravity, [character(len=24) :: 'none', 'tree'], &
                [SELF_GRAVITY_NONE, SELF_GRAVITY_TREE], o%self_gravity)
    call choose('softening', p%softening, [character(len=24) :: 'kernel', 'fixed'], &
                [SOFTENING_KERNEL, SOFTENING_FIXED], o%softening)
    call choose('external_potential', p%external_potential, [character(len=24) :: 'none', &
                                                             'point-mass', 'paczynski-wiita'], &
                [POTENTIAL_NONE, POTENTIAL_POINT_MASS, POTENTIAL_PACZYNSKI_WIITA], &
                o%external_potential)

    ! Each name key maps its value to the core's id; the names are those of
    ! sphbench.core (an unknown one is an input error listing them).
    call choose('physics', p%physics, [character(len=24) :: 'newtonian', 'special-relativistic', &
                                       'general-relativistic'], &
                [PHYSICS_NEWTONIAN, PHYSICS_SPECIAL_RELATIVISTIC, PHYSICS_GENERAL_RELATIVISTIC], &
                o%physics)
    call choose('sr_dissipation', p%sr_dissipation, [character(len=24) :: 'pressure', 'jump'], &
                [SR_DISSIPATION_PRESSURE, SR_DISSIPATION_JUMP], o%sr_dissipation)
    call choose('energy_variable', p%energy_variable, [character(len=24) :: 'energy', &
                                                       'entropy'], &
                [ENERGY_VARIABLE_ENERGY, ENERGY_VARIABLE_ENTROPY], o%energy_variable)
    call choose('cond_signal', p%cond_signal, [character(len=24) :: 'price2008', 'linear', &
                                               'velocity', 'approach-linear'], &
                [COND_SIGNAL_PRICE, COND_SIGNAL_LINEAR, COND_SIGNAL_VELOCITY, &
                 COND_SIGNAL_APPROACH_LINEAR], o%cond_signal)
    call choose('kernel', p%kernel, [character(len=24) :: 'M4', 'M5', 'M6', 'WendlandC2', &
                                     'WendlandC4', 'WendlandC6'], &
                [KERNEL_M4, KERNEL_M5, KERNEL_M6, KERNEL_WENDLAND_C2, KERNEL_WENDLAND_C4, &
                 KERNEL_WENDLAND_C6], o%kernel)
    call choose('formulation', p%formulation, [character(len=24) :: 'variational', 'vanilla'], &
                [FORM_VARIATIONAL, FORM_VANILLA], o%formulation)
    call choose('av_switch', p%av_switch, [character(len=24) :: 'none', 'morris-monaghan', &
                                           'cullen-dehnen', 'entropy', 'entropy-noise', &
                                           'rosswog2020'], &
                [AV_SWITCH_NONE, AV_SWITCH_MORRIS_MONAGHAN, AV_SWITCH_CULLEN_DEHNEN, &
                 AV_SWITCH_ENTROPY, AV_SWITCH_ENTROPY_NOISE, AV_SWITCH_ROSSWOG2020], o%av_switch)
    call choose('cond_switch', p%cond_switch, [character(len=24) :: 'none', 'price2008'], &
                [COND_SWITCH_NONE, COND_SWITCH_PRICE], o%cond_switch)
    call choose('gradient', p%gradient, [character(len=24) :: 'kernel', 'matrix'], &
                [GRADIENT_KERNEL, GRADIENT_MATRIX], o%gradient)
    call choose('volume', p%volume, [character(len=24) :: 'mass', 'pressure'], &
                [VOLUME_MASS, VOLUME_PRESSURE], o%volume)
    call choose('reconstruction', p%reconstruction, [character(len=24) :: 'none', 'van-leer'], &
                [RECONSTRUCTION_NONE, RECONSTRUCTION_VAN_LEER], o%reconstruction)
    do axis = 1, 3
      call choose('boundary', p%boundary(axis), [character(len=24) :: 'open', 'periodic', &
                                                  'mirror'], &
                  [BOUNDARY_OPEN, BOUNDARY_PERIODIC, BOUNDARY_MIRROR], o%boundary(axis))
    end do

  contains

    !> id = ids(k) for value == names(k); otherwise (and after an earlier
    !> error) the first error stands.
    subroutine choose(key, value, names, ids, id)
      character(len=*), intent(in) :: key, value, names(:)
      integer, intent(in) :: ids(:)
      integer, intent(inout) :: id
      character(len=:), allocatable :: known
      integer :: k
      if (status /= SPH_OK) return
      do k = 1, size(names)
        if (trim(value) == trim(names(k))) then
          id = ids(k)
          return
        end if
      end do
      known = trim(names(1))
      do k = 2, size(names)
        known = known//', '//trim(names(k))
      end do
      call set_error(status, message, SPH_ERR_INPUT, 'unknown '//key//" '"//trim(value)// &
                     "'; known: "//known)
    end subroutine choose

  end subroutine make_options

  !> The run parameters as /Parameters attributes of the output snapshot.
  subroutine output_parameters(p, steps, list)
    type(run_parameters_t), intent(in) :: p
    integer, intent(in) :: steps
    type(snapshot_params_t), intent(out) :: list
    call param_add(list, 'code', 'sphcore')
    call param_add(list, 'ic_file', p%ic_file)
    call param_add(list, 'output_file', p%output_file)
    call param_add(list, 't_end', p%t_end)
    call param_add(list, 'steps', steps)
    call param_add(list, 'ndim', p%ndim)
    call param_add(list, 'kernel', p%kernel)
    call param_add(list, 'eta', p%eta)
    call param_add(list, 'h_tolerance', p%h_tolerance)
    call param_add(list, 'h_max_iterations', p%h_max_iterations)
    call param_add(list, 'gamma', p%gamma)
    call param_add(list, 'formulation', p%formulation)
    call param_add(list, 'alpha', p%alpha)
    call param_add(list, 'alpha_min', p%alpha_min)
    call param_add(list, 'alpha_max', p%alpha_max)
    call param_add(list, 'beta', p%beta)
    call param_add(list, 'av_switch', p%av_switch)
    call param_add(list, 'av_decay', p%av_decay)
    call param_add(list, 'alpha_u', p%alpha_u)
    call param_add(list, 'cond_switch', p%cond_switch)
    call param_add(list, 'courant', p%courant)
    call param_add(list, 'force_factor', p%force_factor)
    call param_add(list, 'dt_min', p%dt_min)
    ! As sphbench/snapshot.py stores a tuple of strings: a JSON list.
    call param_add(list, 'boundary', '["'//trim(p%boundary(1))//'", "'// &
                   trim(p%boundary(2))//'", "'//trim(p%boundary(3))//'"]')
    call param_add(list, 'lower', p%lower)
    call param_add(list, 'upper', p%upper)
    call param_add(list, 'gravity', p%gravity)
    call param_add(list, 'gradient', p%gradient)
    call param_add(list, 'volume', p%volume)
    call param_add(list, 'volume_exponent', p%volume_exponent)
    call param_add(list, 'reconstruction', p%reconstruction)
    call param_add(list, 'physics', p%physics)
    call param_add(list, 'sr_dissipation', p%sr_dissipation)
    call param_add(list, 'energy_variable', p%energy_variable)
    call param_add(list, 'cond_signal', p%cond_signal)
    call param_add(list, 'self_gravity', p%self_gravity)
    call param_add(list, 'gravitational_constant', p%gravitational_constant)
    call param_add(list, 'opening_angle', p%opening_angle)
    call param_add(list, 'softening', p%softening)
    call param_add(list, 'softening_length', p%softening_length)
    call param_add(list, 'free_fall_factor', p%free_fall_factor)
    call param_add(list, 'orbit_factor', p%orbit_factor)
    call param_add(list, 'external_potential', p%external_potential)
    call param_add(list, 'potential_mass', p%potential_mass)
    call param_add(list, 'potential_centre', p%potential_centre)
    call param_add(list, 'schwarzschild_radius', p%schwarzschild_radius)
    call param_add(list, 'pairs_per_thread', p%pairs_per_thread)
    call param_add(list, 'metric', p%metric)
    call param_add(list, 'black_hole_mass', p%black_hole_mass)
    call param_add(list, 'black_hole_spin', p%black_hole_spin)
    call param_add(list, 'test_particles', merge(1, 0, p%test_particles))
    call param_add(list, 'accretion_radius', p%accretion_radius)
    call param_add(list, 'frame_velocity', p%frame_velocity)
    call param_add(list, 'max_steps', p%max_steps)
    call param_add(list, 'log_every', p%log_every)
    call param_add(list, 'log_file', p%log_file)
    call param_add(list, 'snapshot_interval', p%snapshot_interval)
    call param_add(list, 'snapshot_every_steps', p%snapshot_every_steps)
    call param_add(list, 'snapshot_prefix', p%snapshot_prefix)
    call param_add(list, 'restart', merge(1, 0, p%restart))
    call param_add(list, 'reorder_every', p%reorder_every)
    call param_add(list, 'balance_threshold', p%balance_threshold)
    call param_add(list, 'symmetric_steps', p%symmetric_steps)
  end subroutine output_parameters

  !> The parameters that shape the evolution, as 'key=value;...' with reals
  !> in full precision.  Stored in every snapshot: a restart with other
  !> values does not continue the original run.  (alpha only sets the
  !> initial coefficients; a restart keeps the snapshot's.)
  function run_signature(p) result(text)
    type(run_parameters_t), intent(in) :: p
    character(len=:), allocatable :: text
    text = 'ndim='//int_text(p%ndim)//';kernel='//trim(p%kernel)//';eta='//real_text(p%eta)// &
      ';h_tolerance='//real_text(p%h_tolerance)//';h_max_iterations='// &
      int_text(p%h_max_iterations)//';gamma='//real_text(p%gamma)//';formulation='// &
      trim(p%formulation)//';alpha_min='//real_text(p%alpha_min)//';alpha_max='// &
      real_text(p%alpha_max)//';beta='//real_text(p%beta)//';av_switch='//trim(p%av_switch)// &
      ';av_decay='//real_text(p%av_decay)//';alpha_u='//real_text(p%alpha_u)// &
      ';cond_switch='//trim(p%cond_switch)//';courant='//real_text(p%courant)// &
      ';force_factor='//real_text(p%force_factor)//';dt_min='//real_text(p%dt_min)// &
      ';boundary='//trim(p%boundary(1))//','//trim(p%boundary(2))//','//trim(p%boundary(3))// &
      ';lower='//reals_text(p%lower)//';upper='//reals_text(p%upper)//';gravity='// &
      reals_text(p%gravity)//';gradient='//trim(p%gradient)//';volume='//trim(p%volume)// &
      ';volume_exponent='//real_text(p%volume_exponent)//';reconstruction='// &
      trim(p%reconstruction)//';snapshot_interval='//real_text(p%snapshot_interval)// &
      ';physics='//trim(p%physics)//';sr_dissipation='//trim(p%sr_dissipation)// &
      ';cond_signal='//trim(p%cond_signal)//';self_gravity='//trim(p%self_gravity)// &
      ';gravitational_constant='//real_text(p%gravitational_constant)//';opening_angle='// &
      real_text(p%opening_angle)//';softening='//trim(p%softening)//';softening_length='// &
      real_text(p%softening_length)//';free_fall_factor='//real_text(p%free_fall_factor)// &
      ';orbit_factor='//real_text(p%orbit_factor)//';external_potential='// &
      trim(p%external_potential)//';potential_mass='//real_text(p%potential_mass)// &
      ';potential_centre='//reals_text(p%potential_centre)//';schwarzschild_radius='// &
      real_text(p%schwarzschild_radius)//';metric='//trim(p%metric)//';black_hole_mass='// &
      real_text(p%black_hole_mass)//';black_hole_spin='//real_text(p%black_hole_spin)// &
      ';test_particles='//merge('T', 'F', p%test_particles)//';accretion_radius='// &
      real_text(p%accretion_radius)//';frame_velocity='//reals_text(p%frame_velocity)// &
      ';energy_variable='//trim(p%energy_variable)
    ! Only when on, so that the snapshots of runs without it keep their signature.
    if (p%symmetric_steps > 0) text = text//';symmetric_steps='//int_text(p%symmetric_steps)
  contains
    function real_text(x) result(s)
      real(dp), intent(in) :: x
      character(len=:), allocatable :: s
      character(len=32) :: buffer
      write (buffer, '(es24.16e3)') x
      s = trim(adjustl(buffer))
    end function real_text
    function reals_text(x) result(s)
      real(dp), intent(in) :: x(3)
      character(len=:), allocatable :: s
      s = real_text(x(1))//','//real_text(x(2))//','//real_text(x(3))
    end function reals_text
    function int_text(i) result(s)
      integer, intent(in) :: i
      character(len=:), allocatable :: s
      character(len=16) :: buffer
      write (buffer, '(i0)') i
      s = trim(buffer)
    end function int_text
  end function run_signature

  !> The keys whose values differ between two run signatures, as 'a, b'
  !> (empty when they agree; keys missing from either count as differing).
  function signature_changes(old, new) result(changed)
    character(len=*), intent(in) :: old, new
    character(len=:), allocatable :: changed
    integer :: first, last, equals
    changed = ''
    first = 1
    do while (first <= len(new))
      last = index(new(first:), ';')
      if (last == 0) then
        last = len(new)
      else
        last = first + last - 2
      end if
      equals = index(new(first:last), '=')
      if (equals > 0) then
        if (index(';'//old//';', ';'//new(first:last)//';') == 0) then
          if (len(changed) > 0) changed = changed//', '
          changed = changed//new(first:first + equals - 2)
        end if
      end if
      first = last + 2
    end do
  end function signature_changes
end module sphcore_setup

program sphcore
  use, intrinsic :: iso_fortran_env, only: output_unit, error_unit, int64
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite, ieee_value, ieee_quiet_nan
  use sph_kinds, only: dp, i8
  use sph_errors, only: SPH_OK, SPH_ERR_INPUT, SPH_ERR_STATE, SPH_ERR_GEOMETRY, SPH_ERR_HALO
  use sph_config, only: sph_options_t, PHYSICS_SPECIAL_RELATIVISTIC, PHYSICS_GENERAL_RELATIVISTIC
  use sph_step, only: step_info_t
  use sph_sr_step, only: background_metric
  use sph_metric, only: spheroidal_radius
  use sph_driver, only: driver_configure, driver_derivatives, driver_step, &
                        driver_sr_derivatives, driver_sr_step, driver_sr_rates, driver_accrete
  use sph_io_hdf5, only: snapshot_t, snapshot_params_t, restart_data_t, read_snapshot, &
                         write_snapshot, snapshot_writer_t, begin_snapshot, add_snapshot_rows, &
                         end_snapshot
  use sphcore_setup, only: run_parameters_t, read_parameters, make_options, &
                           output_parameters, run_signature, signature_changes, PATH_LEN
  use sph_ordering, only: morton_order
  use mpi_f08, only: MPI_Init, MPI_Finalize, MPI_Initialized, MPI_Abort, MPI_COMM_WORLD, &
                     MPI_Wtime
  use sph_mpi_domain, only: domain_t, domain_start, balance, migrate, build_halo, drop_halo, &
                            share_to_root, global_max, global_min, global_sum, &
                            global_sum_int, reduce_step_info
  use sph_exact_sum, only: exact_sum_t, exact_add, exact_value
  !$ use omp_lib, only: omp_get_max_threads
  implicit none

  !> Exit codes.
  integer, parameter :: EXIT_RUN_FAILED = 1, EXIT_USAGE = 2
  integer, parameter :: TEXT_LEN = 2048
  !> Distributed: steps between two balancings at least.
  integer, parameter :: BALANCE_STEPS = 10
  !> What limited a step: the Courant, force or gravity (free-fall, sink
  !> orbits) criterion of the core, or landing on an output time or on t_end.
  integer, parameter :: LIMIT_NONE = 0, LIMIT_COURANT = 1, LIMIT_FORCE = 2, &
                        LIMIT_OUTPUT = 3, LIMIT_END = 4, LIMIT_GRAVITY = 5
  character(len=7), parameter :: LIMIT_NAMES(0:5) = [character(len=7) :: &
    'none', 'courant', 'force', 'output', 't_end', 'gravity']

  type(run_parameters_t) :: par
  type(sph_options_t) :: opt
  type(snapshot_t) :: snap
  !> MPI: the decomposition over the ranks; with more than one rank
  !> (`distributed`) snap holds this rank's particles, and rank 0 writes
  !> the snapshots from every rank's in turn.
  type(domain_t) :: dom
  logical :: distributed
  !> Started by an MPI launcher (mpirun, srun, ...): MPI is initialised.
  logical :: launched
  !> The rank's seconds of work in the core's steps since the last
  !> balancing, its waits for the other ranks left out (the cost).
  real(dp) :: step_seconds
  integer :: steps_since_balance
  !> Seconds of this rank in distributed steps, and in the core's step
  !> within them (its halo refresh included); the rest is the decomposition.
  real(dp) :: total_seconds = 0.0_dp, core_seconds = 0.0_dp
  !> Snapshots written (the final one included), their bytes and seconds
  !> (rank 0's: it writes every rank's share in turn).
  integer :: snapshots_written = 0
  integer(i8) :: snapshot_bytes = 0
  real(dp) :: snapshot_seconds = 0.0_dp
  type(step_info_t) :: info
  character(len=PATH_LEN) :: param_file
  character(len=TEXT_LEN) :: message
  character(len=32) :: text
  integer :: status, nargs, arg_length, steps, nthreads, n, nd, limiter, log_unit
  integer :: last_snapshot_step, ns
  !> Gas particles in the initial-conditions file (n: this rank's share), and
  !> how many of them are frozen.
  integer :: n_file, frozen_count
  !> Gas particles that the steps update (not frozen), at the end.
  integer :: updated
  !> The exact sums of the logged totals (9 totals, then 9 counts of terms
  !> that were not finite), filled by add_terms and read by gas_totals.
  type(exact_sum_t) :: gas_sums(18)
  integer(i8) :: accreted_total
  !> GR accretion radius: totals of the particles removed (see restart_data_t%absorbed).
  real(dp) :: absorbed(8)
  !> Energy the gas gives up to keep its entropy after an accretion (sr_rates).
  real(dp) :: released
  integer(i8) :: next_output, next_snapshot, limit_count(LIMIT_COURANT:LIMIT_GRAVITY)
  integer(int64) :: clock_start, clock_end, clock_rate
  real(dp) :: time, t_end, target, t_output, dt, dt_next, energy0, energy, wall
  real(dp) :: dt_smallest, dt_largest, dt_sum
  logical :: output_target, exists, logging
  !> physics = 'special-relativistic': the state also holds S and epsilon
  !> (snap%momentum, snap%energy) and the steps are those of sph_sr_step.
  logical :: relativistic
  character(len=:), allocatable :: changed

  ! ------------------------------------------------------------ arguments
  nargs = command_argument_count()
  if (nargs == 1) then
    call get_command_argument(1, param_file, arg_length, status)
    if (status /= 0) call die(EXIT_USAGE, 'the parameter file name is too long')
    if (param_file == '-h' .or. param_file == '--help') then
      call usage(output_unit)
      stop
    end if
  else
    call usage(error_unit)
    error stop EXIT_USAGE, quiet=.true.
  end if

  ! MPI only under an MPI launcher: a singleton MPI_Init costs 0.4 s (OpenMPI
  ! 4.1 on this machine), more than a short run itself.
  launched = launched_by_mpi()
  if (launched) then
    call MPI_Init()
    call domain_start(dom)
  end if
  ! Every rank reads the same parameters and header, each its share of the
  ! gas: an input error ends all of them alike.
  ! ------------------------------------------------------------ input
  call read_parameters(trim(param_file), par, status, message)
  if (status /= SPH_OK) call die(EXIT_USAGE, message)
  call make_options(par, opt, status, message)
  if (status /= SPH_OK) call die(EXIT_USAGE, trim(param_file)//': '//message)
  call driver_configure(opt, status, message)
  if (status /= SPH_OK) call die(EXIT_USAGE, trim(param_file)//': invalid options: '//message)

  ! On several ranks each reads only its share of the gas (the header and
  ! the sinks whole), and they agree on any failure of a read.
  if (dom%ranks > 1) then
    call read_snapshot(trim(par%ic_file), snap, status, message, part=dom%rank, &
                       parts=dom%ranks, total=n_file)
    call dom%agree(status, message)
  else
    call read_snapshot(trim(par%ic_file), snap, status, message, total=n_file)
  end if
  if (status /= SPH_OK) call die(EXIT_USAGE, 'cannot read the initial conditions (ic_file): ' &
                                 //message)
  if (snap%ndim /= par%ndim) then
    write (message, '(a,i0,a,i0,a)') ': ndim = ', par%ndim, &
      ' but the initial conditions have Header/Dimension = ', snap%ndim, ' ('
    call die(EXIT_USAGE, trim(param_file)//trim(message)//trim(par%ic_file)//')')
  end if
  if (par%restart .and. .not. snap%has_restart_data) then
    call die(EXIT_USAGE, trim(param_file)//': restart = .true. but '//trim(par%ic_file)// &
             ' holds no restart data (RestartData and the derivative fields of a sphcore '// &
             'snapshot)')
  end if
  relativistic = opt%physics == PHYSICS_SPECIAL_RELATIVISTIC .or. &
                 opt%physics == PHYSICS_GENERAL_RELATIVISTIC
  ! S and epsilon are evolved, not functions of the other fields (the
  ! primitives are recovered from them only to round-off): a relativistic
  ! restart needs them, and a Newtonian run cannot continue a relativistic one.
  if (par%restart .and. relativistic .and. .not. snap%relativistic) then
    call die(EXIT_USAGE, trim(param_file)//": physics = '"//trim(par%physics)//"' and restart "// &
             '= .true. but '//trim(par%ic_file)//' holds no PartType0/CanonicalMomentum and '// &
             'PartType0/CanonicalEnergy (not a relativistic sphcore snapshot)')
  end if
  if (par%restart .and. .not. relativistic .and. snap%relativistic) then
    call die(EXIT_USAGE, trim(param_file)//": physics = 'newtonian' but "// &
             trim(par%ic_file)//' is a relativistic snapshot (it holds '// &
             "CanonicalMomentum and CanonicalEnergy): set physics = 'special-relativistic' "// &
             "or 'general-relativistic'")
  end if
  ! Output paths are checked now rather than after a long run.
  call require_directory('output_file', par%output_file)
  if (par%snapshot_interval > 0.0_dp .or. par%snapshot_every_steps > 0) &
    call require_directory('snapshot_prefix', par%snapshot_prefix)
  t_end = par%t_end
  if (t_end < snap%time) then
    call die(EXIT_USAGE, trim(param_file)//': t_end is before the time of the initial '// &
             'conditions (Header/Time of '//trim(par%ic_file)//')')
  end if

  n = snap%n
  nd = snap%ndim
  if (.not. par%restart) then
    ! The state of a new sphbench Particles / Simulation: derived fields
    ! start as Particles.__post_init__ leaves them, alpha and alpha_u as
    ! Simulation.__init__ sets them (also when ic_file is a sphcore snapshot).
    if (allocated(snap%acc)) deallocate (snap%acc, snap%dudt, snap%omega, snap%sound_speed, &
                                         snap%alpha_u, snap%divv)
    allocate (snap%acc(nd, n), snap%dudt(n), snap%omega(n), snap%sound_speed(n), &
              snap%alpha_u(n), snap%divv(n))
    snap%acc = 0.0_dp
    snap%dudt = 0.0_dp
    snap%omega = 1.0_dp
    snap%sound_speed = 0.0_dp
    snap%divv = 0.0_dp
    if (allocated(snap%potential)) deallocate (snap%potential)
    allocate (snap%potential(n), source=0.0_dp)
    snap%sink_acc = 0.0_dp
    snap%sink_potential = 0.0_dp
    ! The pressure of the file is kept, as Particles keep a given pressure:
    ! with pressure volumes the first X = P^k comes from it when it is
    ! positive everywhere (0 when the file has none, as in every file
    ! `sphbench ic` wrote from Particles.create).
    if (par%av_switch == 'none') then
      snap%alpha = par%alpha
    else
      snap%alpha = par%alpha_min
    end if
    snap%alpha_u = par%alpha_u
    ! As Particles.__post_init__: S and epsilon start at zero; the
    ! relativistic initialisation sets them from v, u and N.
    if (allocated(snap%momentum)) deallocate (snap%momentum, snap%energy)
    if (relativistic) then
      allocate (snap%momentum(nd, n), snap%energy(n))
      snap%momentum = 0.0_dp
      snap%energy = 0.0_dp
    end if
  end if
  ! Every snapshot of this run holds the whole state.
  snap%has_restart_data = .true.
  snap%relativistic = relativistic
  ns = snap%ns
  accreted_total = 0
  absorbed = 0.0_dp
  if (par%restart) absorbed = snap%restart%absorbed
  if (relativistic .and. ns > 0) call die(EXIT_USAGE, trim(par%ic_file)//' holds sinks '// &
                                          '(PartType5), which relativistic runs do not support')

  dom%ndim = nd
  distributed = dom%ranks > 1

  nthreads = 1
  !$ nthreads = omp_get_max_threads()
  frozen_count = count(snap%frozen /= 0)
  if (distributed) frozen_count = global_sum_int(dom, frozen_count)
  if (dom%rank == 0) then
    write (output_unit, '(a,i0,a,i0,a,i0,a)') 'sphcore: ', n_file, ' particles (', &
      frozen_count, ' frozen), ndim = ', nd, ', kernel '//trim(par%kernel)//', '// &
      trim(par%formulation)//', '//trim(par%physics)
    write (output_unit, '(a,es12.5,a,es12.5,a,i0,a,i0,a)') 'sphcore: from t = ', snap%time, &
      ' to t_end = ', t_end, ' with ', nthreads, ' OpenMP thread(s) on each of ', dom%ranks, &
      ' MPI rank(s)'
  end if
  if (distributed) then
    ! Each rank holds its share of the file's particles, then the key ranges
    ! are balanced.
    ! One process refuses an empty file in its first evaluation; a rank
    ! without particles is normal here, so the whole file is checked now.
    if (n_file < 1 .and. ns < 1) call die(EXIT_USAGE, 'initial conditions '//trim(par%ic_file)// &
                                     ': need at least one particle or sink')
    dom%owned = snap%n
    call balance(dom, opt, snap, 1.0_dp)
    n = snap%n
  end if
  step_seconds = 0.0_dp
  steps_since_balance = 0

  ! ------------------------------------------------------------ start or restart
  call system_clock(clock_start, clock_rate)
  time = snap%time
  if (par%restart) then
    ! Everything the next step depends on comes from the snapshot: the
    ! derivative fields of the last evaluation (at the predicted state, so
    ! they cannot be recomputed from x, v and u) and the time-step limits.
    steps = int(snap%restart%steps)
    info%dt_courant = snap%restart%dt_courant
    info%dt_force = snap%restart%dt_force
    info%dt_gravity = snap%restart%dt_gravity
    info%potential_energy = snap%restart%potential_energy
    info%h_iterations = 0
    energy0 = snap%restart%initial_energy
    next_output = snap%restart%next_output
    next_snapshot = snap%restart%next_snapshot
    write (output_unit, '(a,i0,a)') 'sphcore: restart at step ', steps, ' from '// &
      trim(par%ic_file)
    if (allocated(snap%restart%signature)) then
      changed = signature_changes(snap%restart%signature, run_signature(par))
      if (len(changed) > 0) write (error_unit, '(a)') 'sphcore: warning: '// &
        trim(par%ic_file)//' was written with other values of: '//changed// &
        '; the restarted run will not be the continuation of that run'
    end if
  else
    if (distributed) then
      call with_halo(initial=.true.)
    else if (relativistic) then
      call driver_sr_derivatives(nd, n, snap%x, snap%v, snap%acc, snap%mass, snap%u, &
                                 snap%dudt, snap%h, snap%rho, snap%omega, snap%pressure, &
                                 snap%sound_speed, snap%alpha, snap%alpha_u, snap%divv, &
                                 snap%potential, snap%frozen, snap%momentum, snap%energy, info, &
                                 status, message)
    else
      call driver_derivatives(nd, n, snap%x, snap%v, snap%acc, snap%mass, snap%u, snap%dudt, &
                              snap%h, snap%rho, snap%omega, snap%pressure, snap%sound_speed, &
                              snap%alpha, snap%alpha_u, snap%divv, snap%potential, snap%frozen, &
                              ns, snap%sink_x, snap%sink_v, snap%sink_acc, snap%sink_spin, &
                              snap%sink_torque, snap%sink_mass, snap%sink_radius, snap%sink_softening, &
                              snap%sink_potential, info, status, message)
    end if
    if (status /= SPH_OK) then
      if (status == SPH_ERR_INPUT .or. status == SPH_ERR_STATE .or. &
          status == SPH_ERR_GEOMETRY) &
        call die(EXIT_USAGE, 'initial conditions '//trim(par%ic_file)//': '//message)
      call die(EXIT_RUN_FAILED, 'initial conditions '//trim(par%ic_file)//': '//message)
    end if
    steps = 0
    energy0 = total_energy()
    next_output = 0
    next_snapshot = 0
  end if
  ! Output times are the multiples k * snapshot_interval after the start.
  if (par%snapshot_interval > 0.0_dp) then
    if (.not. par%restart) next_output = floor(time/par%snapshot_interval, i8)
    do while (real(next_output, dp)*par%snapshot_interval <= time)
      next_output = next_output + 1
    end do
  end if
  dt_next = py_min(py_min(info%dt_courant, info%dt_force), info%dt_gravity)
  dt = 0.0_dp
  limiter = LIMIT_NONE
  limit_count = 0
  dt_smallest = huge(1.0_dp)
  dt_largest = 0.0_dp
  dt_sum = 0.0_dp
  last_snapshot_step = -1

  call open_log()
  if (.not. par%restart) then
    call log_state()
    if (par%snapshot_interval > 0.0_dp .or. par%snapshot_every_steps > 0) call numbered_snapshot()
  end if

  ! ------------------------------------------------------------ evolution
  ! Simulation.run(t_end, stop_times=output times) in sphbench/core.py, line
  ! for line (with Python's min and max, which return the first argument on
  ! ties and NaN): each output time is a target the steps land on exactly.
  evolution: do
    target = t_end
    output_target = .false.
    if (par%snapshot_interval > 0.0_dp) then
      t_output = real(next_output, dp)*par%snapshot_interval
      if (time < t_output .and. t_output < t_end) then
        target = t_output
        output_target = .true.
      end if
    end if
    do while (time < target*(1.0_dp - 1.0e-14_dp))
      if (steps >= par%max_steps) then
        write (text, '(i0)') par%max_steps
        call die(EXIT_RUN_FAILED, 'more than '//trim(text)//' steps before t = '// &
                 real_text(target)//' (max_steps)')
      end if
      limiter = merge(LIMIT_FORCE, LIMIT_COURANT, info%dt_force < info%dt_courant)
      if (info%dt_gravity < py_min(info%dt_courant, info%dt_force)) limiter = LIMIT_GRAVITY
      dt = py_min(dt_next, target - time)
      if (target - (time + dt) < 1.0e-12_dp*py_max(target, 1.0_dp)) dt = target - time
      if (dt /= dt_next) limiter = merge(LIMIT_OUTPUT, LIMIT_END, output_target)
      if (.not. ieee_is_finite(dt)) &
        call die(EXIT_RUN_FAILED, 'no finite time step (dt = '//real_text(dt)// &
                 '); is everything at rest?')
      if (par%symmetric_steps > 0) call symmetric_dt()
      if (distributed) then
        call distributed_step()
      else
        call core_step()
      end if
      call stop_if_failed()
      time = time + dt
      steps = steps + 1
      if (time > target - 1.0e-12_dp*py_max(target, 1.0_dp)) time = target
      if (ns > 0 .and. (n > 0 .or. distributed)) call accrete_particles()
      if (par%accretion_radius > 0.0_dp) call absorb_particles()
      dt_next = py_min(py_min(info%dt_courant, info%dt_force), info%dt_gravity)

      limit_count(limiter) = limit_count(limiter) + 1
      dt_smallest = min(dt_smallest, dt)
      dt_largest = max(dt_largest, dt)
      dt_sum = dt_sum + dt
      if (par%log_every > 0) then
        if (mod(steps, par%log_every) == 0) call log_state()
      end if
      ! Distributed, the memory order is each rank's (and changes no result).
      if (par%reorder_every > 0 .and. .not. distributed) then
        if (mod(steps, par%reorder_every) == 0) call reorder_particles()
      end if
      if (par%snapshot_every_steps > 0) then
        if (mod(steps, par%snapshot_every_steps) == 0) call numbered_snapshot()
      end if
    end do
    if (.not. output_target) exit evolution
    if (last_snapshot_step /= steps) call numbered_snapshot()
    next_output = next_output + 1
  end do evolution
  ! An end that is itself an output time gets its numbered snapshot too, so a
  ! run stopped there and restarted numbers its snapshots as one that was not.
  if (par%snapshot_interval > 0.0_dp .and. last_snapshot_step /= steps) then
    if (real(next_output, dp)*par%snapshot_interval == time) then
      call numbered_snapshot()
      next_output = next_output + 1
    end if
  end if
  call system_clock(clock_end)
  wall = real(clock_end - clock_start, dp)/real(max(clock_rate, 1_int64), dp)
  energy = total_energy()
  if (par%log_every > 0) then
    if (mod(steps, par%log_every) /= 0) call log_state()
  end if

  ! ------------------------------------------------------------ output
  call save_state(trim(par%output_file))
  if (logging) close (log_unit)
  if (distributed) call report_domain()
  updated = count(snap%frozen(1:snap%n) == 0)
  if (distributed) updated = global_sum_int(dom, updated)
  if (dom%rank /= 0) then
    call MPI_Finalize()
    stop
  end if

  write (text, '(f16.3)') wall
  write (output_unit, '(a,i0,a)') 'sphcore: done: ', steps, ' steps to t = '//real_text(time)// &
    ' in '//trim(adjustl(text))//' s'
  write (output_unit, '(a,a,a,a,a,es10.3)') 'sphcore: energy ', real_text(energy0), ' -> ', &
    real_text(energy), ', relative change ', relative_change(energy, energy0)
  if (sum(limit_count) > 0) then
    write (output_unit, '(a,es10.3,a,es10.3,a,es10.3,a,5(a,i0))') 'sphcore: dt min ', &
      dt_smallest, ', mean ', dt_sum/real(sum(limit_count), dp), ', max ', dt_largest, &
      '; steps limited by', ' courant ', limit_count(LIMIT_COURANT), ', force ', &
      limit_count(LIMIT_FORCE), ', gravity ', limit_count(LIMIT_GRAVITY), ', output ', &
      limit_count(LIMIT_OUTPUT), ', t_end ', limit_count(LIMIT_END)
  end if
  if (wall > 0.0_dp) write (output_unit, '(a,es10.3)') 'sphcore: particle updates per second ', &
    real(updated, dp)*real(sum(limit_count), dp)/wall
  if (snapshot_seconds > 0.0_dp) write (output_unit, '(a,i0,a,f0.1,a,f0.3,a,f0.1,a)') &
    'sphcore: snapshots: ', snapshots_written, ' written, ', real(snapshot_bytes, dp)/1.0e6_dp, &
    ' MB in ', snapshot_seconds, ' s (', real(snapshot_bytes, dp)/1.0e6_dp/snapshot_seconds, &
    ' MB/s, rank 0 writing every rank''s share)'
  write (output_unit, '(a)') 'sphcore: wrote '//trim(par%output_file)
  if (launched) call MPI_Finalize()

contains

  !> Print the message to standard error and stop with the exit code.
  !> With MPI every rank knows the error (an input error, or one that the
  !> ranks agreed on, sph_mpi_domain%domain_agree): rank 0 prints it, and
  !> all end with the same exit code.  An error of one rank alone (`alone`:
  !> rank 0 writing a file) prints there and aborts the others.
  subroutine die(code, text, alone)
    integer, intent(in) :: code
    character(len=*), intent(in) :: text
    logical, intent(in), optional :: alone
    logical :: started, by_itself
    flush (output_unit)
    by_itself = .false.
    if (present(alone)) by_itself = alone
    call MPI_Initialized(started)
    if (.not. started .or. dom%rank == 0 .or. by_itself) &
      write (error_unit, '(a)') 'sphcore: error: '//trim(text)
    flush (error_unit)
    if (started) then
      if (by_itself .and. dom%ranks > 1) call MPI_Abort(MPI_COMM_WORLD, code)
      call MPI_Finalize()
    end if
    error stop code, quiet=.true.
  end subroutine die

  !> Whether an MPI launcher started this process: the rank variables of
  !> OpenMPI, of PMI (MPICH, Intel MPI, Slurm) and of PMIx.
  logical function launched_by_mpi()
    character(len=*), parameter :: names(5) = [character(len=20) :: 'OMPI_COMM_WORLD_SIZE', &
                                               'PMI_SIZE', 'PMI_RANK', 'PMIX_RANK', &
                                               'MV2_COMM_WORLD_SIZE']
    integer :: k, length, found
    launched_by_mpi = .false.
    do k = 1, size(names)
      call get_environment_variable(trim(names(k)), length=length, status=found)
      if (found == 0) launched_by_mpi = .true.
    end do
  end function launched_by_mpi

  !> The core's initial evaluation or its step of length dt on this rank's
  !> particles and their halo, redone from a copy with a thicker halo when
  !> the ranks find it was too thin; then the halo is dropped and the time-
  !> step limits are taken over all ranks.  status and message are those
  !> every rank agreed on.
  subroutine with_halo(initial, rates)
    logical, intent(in) :: initial
    !> With initial: the relativistic rates of the current state, S kept
    !> (after the accretion boundary; sets `released`).
    logical, intent(in), optional :: rates
    type(snapshot_t) :: backup
    real(dp) :: thicken, core_started, waited
    logical :: rates_only
    rates_only = .false.
    if (present(rates)) rates_only = rates
    backup = snap
    thicken = 1.0_dp
    do
      call build_halo(dom, opt, snap, merge(0.0_dp, dt, initial), thicken)
      n = snap%n
      core_started = MPI_Wtime()
      waited = dom%comm_seconds
      if (rates_only) then
        call driver_sr_rates(nd, n, snap%x, snap%v, snap%acc, snap%mass, snap%u, snap%dudt, &
                             snap%h, snap%rho, snap%omega, snap%pressure, snap%sound_speed, &
                             snap%alpha, snap%alpha_u, snap%divv, snap%potential, snap%frozen, &
                             snap%momentum, snap%energy, .not. par%test_particles, released, &
                             info, status, message, halo=dom%halo, exchanger=dom)
      else if (initial .and. relativistic) then
        call driver_sr_derivatives(nd, n, snap%x, snap%v, snap%acc, snap%mass, snap%u, &
                                   snap%dudt, snap%h, snap%rho, snap%omega, snap%pressure, &
                                   snap%sound_speed, snap%alpha, snap%alpha_u, snap%divv, &
                                   snap%potential, snap%frozen, snap%momentum, snap%energy, &
                                   info, status, message, halo=dom%halo, exchanger=dom)
      else if (initial) then
        call driver_derivatives(nd, n, snap%x, snap%v, snap%acc, snap%mass, snap%u, &
                                snap%dudt, snap%h, snap%rho, snap%omega, snap%pressure, &
                                snap%sound_speed, snap%alpha, snap%alpha_u, snap%divv, &
                                snap%potential, snap%frozen, ns, snap%sink_x, snap%sink_v, &
                                snap%sink_acc, snap%sink_spin, snap%sink_torque, snap%sink_mass, &
                                snap%sink_radius, snap%sink_softening, snap%sink_potential, &
                                info, status, message, halo=dom%halo, exchanger=dom)
      else
        if (relativistic) then
          call driver_sr_step(dt, nd, n, snap%x, snap%v, snap%acc, snap%mass, snap%u, &
                              snap%dudt, snap%h, snap%rho, snap%omega, snap%pressure, &
                              snap%sound_speed, snap%alpha, snap%alpha_u, snap%divv, &
                              snap%potential, snap%frozen, snap%momentum, snap%energy, info, &
                              status, message, halo=dom%halo, exchanger=dom)
        else
          call driver_step(dt, nd, n, snap%x, snap%v, snap%acc, snap%mass, snap%u, &
                           snap%dudt, snap%h, snap%rho, snap%omega, snap%pressure, &
                           snap%sound_speed, snap%alpha, snap%alpha_u, snap%divv, &
                           snap%potential, snap%frozen, ns, snap%sink_x, snap%sink_v, &
                           snap%sink_acc, snap%sink_spin, snap%sink_torque, snap%sink_mass, &
                           snap%sink_radius, snap%sink_softening, snap%sink_potential, info, &
                           status, message, halo=dom%halo, exchanger=dom)
        end if
        core_seconds = core_seconds + (MPI_Wtime() - core_started)
        ! The cost for balancing: the rank's own work, not its waits for the
        ! others (in the halo refresh), nor the time outside the core's step
        ! (rank 0 writing logs and snapshots would otherwise look costly or,
        ! for the others waiting for it, make them look so).
        step_seconds = step_seconds + (MPI_Wtime() - core_started) - (dom%comm_seconds - waited)
      end if
      call dom%agree(status, message)
      if (status /= SPH_ERR_HALO) exit
      snap = backup
      thicken = 1.5_dp*thicken
      dom%redone = dom%redone + 1
    end do
    call drop_halo(dom, snap)
    n = snap%n
    call reduce_step_info(dom, info)
  end subroutine with_halo

  !> The core's step of length dt on this process's particles.
  subroutine core_step()
    if (relativistic) then
      call driver_sr_step(dt, nd, n, snap%x, snap%v, snap%acc, snap%mass, snap%u, &
                          snap%dudt, snap%h, snap%rho, snap%omega, snap%pressure, &
                          snap%sound_speed, snap%alpha, snap%alpha_u, snap%divv, &
                          snap%potential, snap%frozen, snap%momentum, snap%energy, info, &
                          status, message)
    else
      call driver_step(dt, nd, n, snap%x, snap%v, snap%acc, snap%mass, snap%u, snap%dudt, &
                       snap%h, snap%rho, snap%omega, snap%pressure, snap%sound_speed, &
                       snap%alpha, snap%alpha_u, snap%divv, snap%potential, snap%frozen, &
                       ns, snap%sink_x, snap%sink_v, snap%sink_acc, snap%sink_spin, &
                       snap%sink_torque, snap%sink_mass, snap%sink_radius, snap%sink_softening, &
                       snap%sink_potential, info, status, message)
    end if
  end subroutine core_step

  subroutine stop_if_failed()
    if (status == SPH_OK) return
    write (text, '(i0)') steps + 1
    call die(EXIT_RUN_FAILED, 'step '//trim(text)//' at t = '//real_text(time)//': '//message)
  end subroutine stop_if_failed

  !> Simulation._symmetric_dt (sphbench/core.py), line for line: each of
  !> symmetric_steps iterations takes a trial step of dt from a copy of the
  !> state (on every rank, without migration), reads the time-step limits at
  !> its end and puts the state back; dt = (tau(start) + tau(end)) / 2, landed
  !> on the target (Hut, Makino & McMillan 1995).
  subroutine symmetric_dt()
    type(snapshot_t) :: saved
    type(step_info_t) :: saved_info
    real(dp) :: tau_end
    integer :: iteration
    saved = snap
    saved_info = info
    do iteration = 1, par%symmetric_steps
      if (distributed) then
        call with_halo(initial=.false.)
      else
        call core_step()
      end if
      call stop_if_failed()
      tau_end = py_min(py_min(info%dt_courant, info%dt_force), info%dt_gravity)
      snap = saved
      n = snap%n
      info = saved_info
      dt = py_min(0.5_dp*(dt_next + tau_end), target - time)
      if (target - (time + dt) < 1.0e-12_dp*py_max(target, 1.0_dp)) dt = target - time
    end do
  end subroutine symmetric_dt

  !> One step over the ranks (with_halo), then every particle to the owner
  !> of its key, and a new balance of the key ranges when the slowest rank's
  !> work reaches balance_threshold times the mean.
  subroutine distributed_step()
    real(dp) :: started, slowest, mean
    started = MPI_Wtime()
    call with_halo(initial=.false.)
    dom%steps = dom%steps + 1
    steps_since_balance = steps_since_balance + 1
    if (status /= SPH_OK) return
    slowest = global_max(dom, step_seconds)
    mean = global_mean(step_seconds)
    if (steps_since_balance >= BALANCE_STEPS .and. slowest >= par%balance_threshold*mean) then
      ! Cost per particle of this rank over the last steps.
      call balance(dom, opt, snap, step_seconds/max(real(snap%n, dp), 1.0_dp))
      dom%balancings = dom%balancings + 1
      step_seconds = 0.0_dp
      steps_since_balance = 0
    else
      call migrate(dom, snap)
    end if
    n = snap%n
    total_seconds = total_seconds + (MPI_Wtime() - started)
  end subroutine distributed_step

  real(dp) function global_mean(value)
    real(dp), intent(in) :: value
    global_mean = global_sum(dom, value)/dom%ranks
  end function global_mean

  !> Halo and communication totals of this run (rank 0 prints those of all).
  subroutine report_domain()
    real(dp) :: halo_mean, halo_max, bytes_mean, comm_max, core_max, rest_max, fewest, most
    real(dp) :: evaluations, guests_mean, nodes_mean, nodes_max, let_mean, let_max, whole, used_mean
    fewest = global_min(dom, real(dom%owned, dp))
    most = global_max(dom, real(dom%owned, dp))
    core_max = global_max(dom, core_seconds)
    rest_max = global_max(dom, total_seconds - core_seconds)
    halo_mean = global_sum(dom, real(dom%halo_received, dp))/dom%ranks/max(dom%steps + 1, 1_i8)
    halo_max = global_max(dom, real(dom%halo_received, dp))/max(dom%steps + 1, 1_i8)
    bytes_mean = global_sum(dom, real(dom%bytes_sent, dp))/dom%ranks/max(dom%steps + 1, 1_i8)
    comm_max = global_max(dom, dom%comm_seconds)
    evaluations = real(max(dom%gravity%evaluations, 1_i8), dp)
    guests_mean = global_mean(real(dom%gravity%guests_sent, dp))/evaluations
    nodes_mean = global_mean(real(dom%gravity%nodes_received, dp))/evaluations
    nodes_max = global_max(dom, real(dom%gravity%nodes_received, dp))/evaluations
    let_mean = global_mean(real(dom%gravity%particles_received, dp))/evaluations
    let_max = global_max(dom, real(dom%gravity%particles_received, dp))/evaluations
    used_mean = global_mean(real(dom%gravity%particles_used, dp))/evaluations
    whole = global_sum(dom, real(dom%owned, dp))
    if (dom%rank /= 0) return
    write (output_unit, '(a,i0,a,f0.1,a,f0.1,a,es10.3,a,f0.3,a,i0,a,i0,a)') 'sphcore: ', &
      dom%ranks, ' ranks: halo per rank per step mean ', halo_mean, ', largest ', halo_max, &
      '; bytes sent per rank per step ', bytes_mean, '; communication ', comm_max, &
      ' s (slowest rank); ', dom%redone, ' steps redone for a thin halo; ', dom%balancings, &
      ' balancings'
    write (output_unit, '(a,f0.3,a,f0.3,a)') 'sphcore: time in steps of the slowest rank: ', &
      core_max, ' s in the core (its halo refresh included), ', rest_max, &
      ' s in the decomposition (halo, migration, copies)'
    write (output_unit, '(a,i0,a,i0)') 'sphcore: particles owned per rank at the end: fewest ', &
      nint(fewest), ', most ', nint(most)
    ! The distributed gravity tree: what a rank receives of the others' cells.
    if (dom%gravity%evaluations > 0) &
      write (output_unit, '(a,i0,a,i0,a,i0,a,i0,a,i0,a,i0,a,i0,a)') &
      'sphcore: gravity tree per rank per evaluation: particles sent to their cells'' ranks ', &
      nint(guests_mean), '; node records received mean ', nint(nodes_mean), ', largest ', &
      nint(nodes_max), '; particle records received mean ', nint(let_mean), ', largest ', &
      nint(let_max), ' (of ', nint(whole), ' particles), summed directly mean ', &
      nint(used_mean)
  end subroutine report_domain

  subroutine usage(unit)
    integer, intent(in) :: unit
    write (unit, '(a)') &
      'usage: sphcore PARAMFILE', &
      '', &
      'Runs an SPH case. PARAMFILE holds a Fortran namelist group, for example', &
      '  &sphcore', &
      "    ic_file = 'ic.hdf5', output_file = 'final.hdf5', t_end = 0.2,", &
      "    ndim = 1, kernel = 'M6', eta = 1.0, gamma = 1.6666666666666667,", &
      "    boundary = 'open', 'open', 'open', lower = 0, 0, 0, upper = 1, 1, 1,", &
      "    snapshot_interval = 0.05, log_file = 'log.csv'", &
      '  /', &
      'Keys: ic_file output_file t_end ndim kernel eta h_tolerance h_max_iterations', &
      '  gamma formulation alpha alpha_min alpha_max beta av_switch av_decay alpha_u', &
      '  cond_switch courant force_factor dt_min boundary lower upper gravity gradient', &
      '  volume volume_exponent reconstruction max_steps log_every log_file', &
      '  snapshot_interval snapshot_every_steps snapshot_prefix restart physics', &
      '  sr_dissipation cond_signal reorder_every self_gravity gravitational_constant', &
      '  opening_angle softening softening_length free_fall_factor orbit_factor', &
      '  external_potential potential_mass potential_centre schwarzschild_radius', &
      '  pairs_per_thread metric black_hole_mass black_hole_spin test_particles', &
      '  accretion_radius frame_velocity energy_variable balance_threshold', &
      '  symmetric_steps', &
      'Sinks (point masses) come from PartType5 of ic_file.', &
      'Defaults are those of sphbench.core.Options. restart = .true. continues the run', &
      'saved in ic_file (any sphcore snapshot) bit for bit. Exit status: 0 on success,', &
      '1 when the run fails, 2 on a usage or input error.', &
      'On R MPI ranks: mpirun -np R sphcore PARAMFILE (the same results, bit for bit).'
  end subroutine usage

  !> Stop with an input error when the directory part of `path` does not exist.
  subroutine require_directory(key, path)
    character(len=*), intent(in) :: key, path
    integer :: slash
    logical :: found
    slash = index(path, '/', back=.true.)
    if (slash <= 1) return
    inquire (file=path(1:slash)//'.', exist=found)
    if (.not. found) call die(EXIT_USAGE, trim(param_file)//': '//key//' '//trim(path)// &
                              ': no directory '//path(1:slash - 1))
  end subroutine require_directory

  !> The state as a snapshot file (atomically: temporary name, then rename).
  !> Distributed, rank 0 writes the file (a collective call): its own
  !> particles with the header, then each other rank's in turn
  !> (share_to_root), so that it never holds the whole set.  The rows are in
  !> the ranks' order; ParticleIDs say which particle is which.
  subroutine save_state(path)
    character(len=*), intent(in) :: path
    type(snapshot_params_t) :: params
    type(snapshot_writer_t) :: writer
    type(snapshot_t) :: part
    integer :: source, total
    real(dp) :: started
    started = MPI_Wtime()
    snap%time = time
    snap%box_size = par%upper - par%lower
    snap%restart = restart_data_t(steps=int(steps, i8), dt_courant=info%dt_courant, &
                                  dt_force=info%dt_force, next_output=next_output, &
                                  next_snapshot=next_snapshot, initial_energy=energy0, &
                                  dt_gravity=info%dt_gravity, &
                                  potential_energy=info%potential_energy, &
                                  absorbed=absorbed, signature=run_signature(par))
    if (.not. distributed) then
      call output_parameters(par, steps, params)
      call write_snapshot(path, snap, params, status, message)
      if (status /= SPH_OK) call die(EXIT_RUN_FAILED, message, alone=.true.)
      call count_snapshot(path, started)
      return
    end if
    total = global_sum_int(dom, dom%owned)
    if (dom%rank == 0) call output_parameters(par, steps, params)
    do source = 0, dom%ranks - 1
      call share_to_root(dom, snap, source, part)
      if (dom%rank /= 0) cycle
      if (source == 0) then
        call begin_snapshot(writer, path, part, params, total, status, message)
      else
        call add_snapshot_rows(writer, part, status, message)
      end if
      if (status /= SPH_OK) call die(EXIT_RUN_FAILED, message, alone=.true.)
    end do
    if (dom%rank /= 0) return
    call end_snapshot(writer, status, message)
    if (status /= SPH_OK) call die(EXIT_RUN_FAILED, message, alone=.true.)
    call count_snapshot(path, started)
  end subroutine save_state

  !> One more snapshot written (rank 0): its size and the seconds since `started`.
  subroutine count_snapshot(path, started)
    character(len=*), intent(in) :: path
    real(dp), intent(in) :: started
    integer(i8) :: bytes
    inquire (file=path, size=bytes)
    snapshots_written = snapshots_written + 1
    snapshot_bytes = snapshot_bytes + max(bytes, 0_i8)
    snapshot_seconds = snapshot_seconds + (MPI_Wtime() - started)
  end subroutine count_snapshot

  !> Accretion onto the sinks after a step (as Simulation.step does): the
  !> sinks take the particles' mass, momentum and angular momentum, and the
  !> accreted particles leave every per-particle array (the others keep
  !> their order).
  !> Distributed, every rank holds all the sinks and the same accretion sums
  !> (over all ranks' particles) merge them the same way everywhere.
  subroutine accrete_particles()
    integer, allocatable :: joined(:), keep(:)
    integer :: count, a
    allocate (joined(n))
    if (distributed) then
      call driver_accrete(nd, n, snap%x, snap%v, snap%acc, snap%mass, snap%frozen, ns, &
                          snap%sink_x, snap%sink_v, snap%sink_acc, snap%sink_spin, &
                          snap%sink_torque, snap%sink_mass, snap%sink_radius, &
                          snap%sink_softening, joined, count, status, message, exchanger=dom)
    else
      call driver_accrete(nd, n, snap%x, snap%v, snap%acc, snap%mass, snap%frozen, ns, &
                          snap%sink_x, snap%sink_v, snap%sink_acc, snap%sink_spin, &
                          snap%sink_torque, snap%sink_mass, snap%sink_radius, &
                          snap%sink_softening, joined, count, status, message)
    end if
    if (status /= SPH_OK) call die(EXIT_RUN_FAILED, 'accretion at t = '//real_text(time)// &
                                   ': '//message)
    keep = pack([(a, a=1, n)], joined == 0)
    if (count > 0) call keep_particles(keep)
    if (distributed) then
      dom%owned = n
      count = global_sum_int(dom, count)
    end if
    accreted_total = accreted_total + count
  end subroutine accrete_particles

  !> The GR accretion boundary after a step (as Simulation._absorb does):
  !> particles whose spheroidal radius is below accretion_radius leave every
  !> per-particle array, their totals added to `absorbed` (exact sums, over
  !> all ranks when distributed), with the energy the others give up to keep
  !> their entropy as their neighbours vanish.
  subroutine absorb_particles()
    integer, allocatable :: keep(:)
    logical, allocatable :: inside(:)
    type(exact_sum_t) :: gone(8)
    real(dp) :: x3(3), s3(3), terms(8)
    integer :: a, k, left, removed, absorbed_in_step
    character(len=120) :: text
    logical :: in_step
    allocate (inside(n))
    do a = 1, n
      x3 = 0.0_dp
      x3(1:nd) = snap%x(:, a)
      inside(a) = spheroidal_radius(background_metric(opt), x3) < par%accretion_radius
    end do
    removed = count(inside)
    left = n - removed
    if (distributed) then
      removed = global_sum_int(dom, removed)
      left = global_sum_int(dom, left)
    end if
    ! Gas with epsilon left within the step (sph_sr_step's absorb_after_drift):
    ! the step must have absorbed these, over all ranks (particles may have
    ! changed rank since).
    in_step = .not. par%test_particles .and. par%energy_variable /= 'entropy'
    if (in_step) then
      absorbed_in_step = info%absorbed
      if (distributed) absorbed_in_step = global_sum_int(dom, absorbed_in_step)
      if (removed /= absorbed_in_step) then
        write (text, '(a,i0,a,i0,a)') 'the step absorbed ', absorbed_in_step, &
          ' particles but ', removed, ' lie inside the accretion radius'
        call die(EXIT_RUN_FAILED, trim(text))
      end if
    end if
    if (removed == 0) return
    if (left == 0) call die(EXIT_RUN_FAILED, 'every particle fell inside the accretion '// &
                            'radius by t = '//real_text(time))
    do a = 1, n
      if (.not. inside(a)) cycle
      x3 = 0.0_dp
      x3(1:nd) = snap%x(:, a)
      s3 = 0.0_dp
      s3(1:nd) = snap%momentum(:, a)
      terms = [snap%mass(a), snap%mass(a)*snap%energy(a), snap%mass(a)*s3, &
               snap%mass(a)*[x3(2)*s3(3) - x3(3)*s3(2), x3(3)*s3(1) - x3(1)*s3(3), &
                             x3(1)*s3(2) - x3(2)*s3(1)]]
      do k = 1, 8
        call exact_add(gone(k), terms(k))
      end do
    end do
    if (distributed) call dom%sum_over_processes(gone)
    do k = 1, 8
      absorbed(k) = absorbed(k) + exact_value(gone(k))
    end do
    accreted_total = accreted_total + removed
    keep = pack([(a, a=1, n)], .not. inside)
    call keep_particles(keep)
    ! Gas with epsilon left within the step, at its drift (sph_sr_step's
    ! absorb_after_drift): the step evaluated the others without it and left
    ! it S and epsilon of the half step; the energy the gas next to it gave up
    ! to keep its entropy is in info (summed over the ranks).
    if (in_step) then
      absorbed(2) = absorbed(2) + info%energy_released
      if (distributed) dom%owned = n
      return
    end if
    ! Test particles and gas with the entropy variable: the others' rates
    ! without them, each keeping its entropy; the energy that takes from them
    ! is the boundary's (sph_sr_step's sr_rates; Simulation._absorb).
    if (distributed) then
      dom%owned = n
      call with_halo(initial=.true., rates=.true.)
    else
      call driver_sr_rates(nd, n, snap%x, snap%v, snap%acc, snap%mass, snap%u, snap%dudt, &
                           snap%h, snap%rho, snap%omega, snap%pressure, snap%sound_speed, &
                           snap%alpha, snap%alpha_u, snap%divv, snap%potential, snap%frozen, &
                           snap%momentum, snap%energy, .not. par%test_particles, released, &
                           info, status, message)
    end if
    if (status /= SPH_OK) call die(EXIT_RUN_FAILED, 'after the accretion at t = '// &
                                   real_text(time)//': '//message)
    absorbed(2) = absorbed(2) + released
  end subroutine absorb_particles

  !> Only the particles `keep` (in that order) stay in every per-particle array.
  subroutine keep_particles(keep)
    integer, intent(in) :: keep(:)
    snap%x = snap%x(:, keep)
    snap%v = snap%v(:, keep)
    snap%acc = snap%acc(:, keep)
    snap%mass = snap%mass(keep)
    snap%u = snap%u(keep)
    snap%dudt = snap%dudt(keep)
    snap%h = snap%h(keep)
    snap%rho = snap%rho(keep)
    snap%omega = snap%omega(keep)
    snap%pressure = snap%pressure(keep)
    snap%sound_speed = snap%sound_speed(keep)
    snap%alpha = snap%alpha(keep)
    snap%alpha_u = snap%alpha_u(keep)
    snap%divv = snap%divv(keep)
    snap%potential = snap%potential(keep)
    snap%frozen = snap%frozen(keep)
    snap%ids = snap%ids(keep)
    if (relativistic) then
      snap%momentum = snap%momentum(:, keep)
      snap%energy = snap%energy(keep)
    end if
    n = size(keep)
    snap%n = n
  end subroutine keep_particles

  !> Every per-particle array of the state (and the ParticleIDs) in Morton
  !> order of the positions; the core's results do not depend on the order.
  subroutine reorder_particles()
    integer, allocatable :: order(:)
    allocate (order(n))
    call morton_order(nd, n, snap%x, order)
    snap%x = snap%x(:, order)
    snap%v = snap%v(:, order)
    snap%acc = snap%acc(:, order)
    snap%mass = snap%mass(order)
    snap%u = snap%u(order)
    snap%dudt = snap%dudt(order)
    snap%h = snap%h(order)
    snap%rho = snap%rho(order)
    snap%omega = snap%omega(order)
    snap%pressure = snap%pressure(order)
    snap%sound_speed = snap%sound_speed(order)
    snap%alpha = snap%alpha(order)
    snap%alpha_u = snap%alpha_u(order)
    snap%divv = snap%divv(order)
    snap%potential = snap%potential(order)
    snap%frozen = snap%frozen(order)
    snap%ids = snap%ids(order)
    if (relativistic) then
      snap%momentum = snap%momentum(:, order)
      snap%energy = snap%energy(order)
    end if
  end subroutine reorder_particles

  !> The next numbered snapshot, PREFIX_NNNN.hdf5.
  subroutine numbered_snapshot()
    character(len=PATH_LEN + 32) :: path
    write (path, '(a,a,i0.4,a)') trim(par%snapshot_prefix), '_', next_snapshot, '.hdf5'
    next_snapshot = next_snapshot + 1
    call save_state(trim(path))
    last_snapshot_step = steps
    if (dom%rank /= 0) return
    write (output_unit, '(a,i0,a)') 'sphcore: snapshot '//trim(path)//' at step ', steps, &
      ', t = '//real_text(time)
    flush (output_unit)
  end subroutine numbered_snapshot

  !> Open the CSV log (appended to on a restart, when it exists).
  subroutine open_log()
    integer :: ios
    character(len=512) :: iomsg
    logging = len_trim(par%log_file) > 0 .and. dom%rank == 0
    if (.not. logging) return
    inquire (file=trim(par%log_file), exist=exists)
    if (par%restart .and. exists) then
      open (newunit=log_unit, file=trim(par%log_file), status='old', action='write', &
            position='append', iostat=ios, iomsg=iomsg)
    else
      open (newunit=log_unit, file=trim(par%log_file), status='replace', action='write', &
            iostat=ios, iomsg=iomsg)
      if (ios == 0) write (log_unit, '(a)') 'step,time,dt,limiter,dt_courant,dt_force,'// &
        'h_iterations,mass,momentum_x,momentum_y,momentum_z,angular_momentum_x,'// &
        'angular_momentum_y,angular_momentum_z,kinetic_energy,thermal_energy,energy,'// &
        'energy_change,dt_gravity,potential_energy,sinks,accreted'
    end if
    ! Only rank 0 opens the log (it is checked before the run starts).
    if (ios /= 0) call die(EXIT_USAGE, 'cannot open log_file '//trim(par%log_file)//': '// &
                           trim(iomsg))
  end subroutine open_log

  !> One log entry: a line on standard output and, with log_file, a CSV row
  !> of the conserved quantities and the time-step statistics.
  subroutine log_state()
    real(dp) :: mass, momentum(3), angular(3), kinetic, thermal, e
    integer :: k
    call conserved(mass, momentum, angular, kinetic, thermal)
    e = kinetic + thermal + info%potential_energy
    if (relativistic) e = total_energy()
    if (dom%rank /= 0) return
    write (output_unit, '(a,i9,a,es22.15,a,es10.3,a,a7,a,es22.15,a,es10.3)') 'step ', steps, &
      '  t = ', time, '  dt = ', dt, ' ', LIMIT_NAMES(limiter), '  E = ', e, '  dE/E0 = ', &
      relative_change(e, energy0)
    flush (output_unit)
    if (.not. logging) return
    write (log_unit, '(i0,a)', advance='no') steps, ','//real_text(time)//','//real_text(dt)// &
      ','//trim(LIMIT_NAMES(limiter))//','//real_text(info%dt_courant)//','// &
      real_text(info%dt_force)//','
    write (log_unit, '(i0,a)', advance='no') info%h_iterations, ','//real_text(mass)
    do k = 1, 3
      write (log_unit, '(a)', advance='no') ','//real_text(momentum(k))
    end do
    do k = 1, 3
      write (log_unit, '(a)', advance='no') ','//real_text(angular(k))
    end do
    write (log_unit, '(a)', advance='no') ','//real_text(kinetic)//','//real_text(thermal)// &
      ','//real_text(e)//','//real_text(relative_change(e, energy0))//','// &
      real_text(info%dt_gravity)//','//real_text(info%potential_energy)
    write (log_unit, '(a,i0,a,i0)') ',', ns, ',', accreted_total
    flush (log_unit)
  end subroutine log_state

  !> Totals over all particles (as Simulation.conserved): mass, momentum,
  !> angular momentum about the origin, kinetic and thermal energy, sinks
  !> included (their spin in the angular momentum).  In a
  !> relativistic run (c = 1, per baryon in m0 c^2): baryon number sum nu,
  !> canonical momentum sum nu S and its moment sum nu x cross S (what
  !> the scheme conserves, Rosswog 2010), the bulk kinetic energy
  !> sum nu (Lorentz factor - 1) and the rest-frame thermal energy sum nu u.
  !> The gas's totals are exact sums (sph_exact_sum), over the ranks too, so
  !> they are the same numbers for any decomposition and any order in
  !> memory, and no rank gathers the particles for them (a collective call
  !> when distributed).  Every rank holds all sinks.
  subroutine conserved(mass, momentum, angular, kinetic, thermal)
    real(dp), intent(out) :: mass, momentum(3), angular(3), kinetic, thermal
    real(dp) :: x(3), v(3), speed, totals(9), terms(9)
    integer :: a
    do a = 1, snap%n
      x = 0.0_dp
      v = 0.0_dp
      x(1:nd) = snap%x(:, a)
      ! The momentum per unit mass: S in a relativistic run, v otherwise.
      if (relativistic) then
        v(1:nd) = snap%momentum(:, a)
        speed = norm2(snap%v(:, a))
        terms(8) = snap%mass(a)*(1.0_dp/sqrt((1.0_dp - speed)*(1.0_dp + speed)) - 1.0_dp)
      else
        v(1:nd) = snap%v(:, a)
        terms(8) = 0.5_dp*snap%mass(a)*sum(snap%v(:, a)**2)
      end if
      terms(1) = snap%mass(a)
      terms(2:4) = snap%mass(a)*v
      terms(5:7) = snap%mass(a)*[x(2)*v(3) - x(3)*v(2), x(3)*v(1) - x(1)*v(3), &
                                 x(1)*v(2) - x(2)*v(1)]
      terms(9) = snap%mass(a)*snap%u(a)
      call add_terms(terms)
    end do
    call gas_totals(totals)
    mass = totals(1)
    momentum = totals(2:4)
    angular = totals(5:7)
    kinetic = totals(8)
    thermal = totals(9)
    ! What the GR accretion radius removed still counts (Simulation.conserved).
    mass = mass + absorbed(1)
    momentum = momentum + absorbed(3:5)
    angular = angular + absorbed(6:8)
    do a = 1, ns
      x = 0.0_dp
      v = 0.0_dp
      x(1:nd) = snap%sink_x(:, a)
      v(1:nd) = snap%sink_v(:, a)
      mass = mass + snap%sink_mass(a)
      momentum = momentum + snap%sink_mass(a)*v
      angular = angular + snap%sink_mass(a)*[x(2)*v(3) - x(3)*v(2), x(3)*v(1) - x(1)*v(3), &
                                             x(1)*v(2) - x(2)*v(1)] + snap%sink_spin(:, a)
      kinetic = kinetic + 0.5_dp*snap%sink_mass(a)*sum(v**2)
    end do
  end subroutine conserved

  !> Kinetic, thermal and gravitational energy of all particles and sinks;
  !> in a relativistic run the canonical energy sum nu epsilon (conserved
  !> by the scheme).  The gas's sum is exact (see `conserved`; collective).
  real(dp) function total_energy() result(e)
    real(dp) :: totals(9), terms(9)
    integer :: a
    terms = 0.0_dp
    do a = 1, snap%n
      if (relativistic) then
        terms(1) = snap%mass(a)*snap%energy(a)
      else
        terms(1) = snap%mass(a)*(0.5_dp*sum(snap%v(:, a)**2) + snap%u(a))
      end if
      call add_terms(terms)
    end do
    call gas_totals(totals)
    if (relativistic) then
      e = totals(1) + absorbed(2)
    else
      e = totals(1) + info%potential_energy
      if (ns > 0) e = e + 0.5_dp*sum(snap%sink_mass*sum(snap%sink_v**2, dim=1))
    end if
  end function total_energy

  !> One particle's terms into the exact sums of `conserved` and
  !> `total_energy`; a term that is not finite is counted instead (exact
  !> sums take finite terms only), and makes its total NaN.
  subroutine add_terms(terms)
    real(dp), intent(in) :: terms(:)
    integer :: k
    do k = 1, size(terms)
      if (ieee_is_finite(terms(k))) then
        call exact_add(gas_sums(k), terms(k))
      else
        call exact_add(gas_sums(size(gas_sums) - size(terms) + k), 1.0_dp)
      end if
    end do
  end subroutine add_terms

  !> The sums add_terms made, over the ranks when distributed, as values
  !> (NaN where a term was not finite); then the sums start again from zero.
  subroutine gas_totals(totals)
    real(dp), intent(out) :: totals(:)
    integer :: k, half
    half = size(gas_sums)/2
    if (distributed) call dom%sum_over_processes(gas_sums)
    do k = 1, size(totals)
      totals(k) = exact_value(gas_sums(k))
      if (exact_value(gas_sums(half + k)) > 0.0_dp) totals(k) = ieee_value(0.0_dp, ieee_quiet_nan)
    end do
    gas_sums = exact_sum_t()
  end subroutine gas_totals

  real(dp) function relative_change(value, reference)
    real(dp), intent(in) :: value, reference
    relative_change = (value - reference)/max(abs(reference), tiny(1.0_dp))
  end function relative_change

  !> A real in full precision, without padding.
  function real_text(x) result(s)
    real(dp), intent(in) :: x
    character(len=:), allocatable :: s
    character(len=32) :: buffer
    write (buffer, '(es24.16e3)') x
    s = trim(adjustl(buffer))
  end function real_text

  !> Python's min(a, b): b only when b < a (so a on ties and when a is NaN).
  pure real(dp) function py_min(a, b)
    real(dp), intent(in) :: a, b
    py_min = a
    if (b < a) py_min = b
  end function py_min

  !> Python's max(a, b): b only when b > a.
  pure real(dp) function py_max(a, b)
    real(dp), intent(in) :: a, b
    py_max = a
    if (b > a) py_max = b
  end function py_max
end program sphcore
