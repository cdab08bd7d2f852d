!> Time integration: derivative evaluation (density, EOS, forces), the
!> global time-step criteria and the kick-drift-kick leapfrog.
!>
!> Work arrays live in a module workspace allocated once and reused, so a
!> step allocates nothing when the particle number does not change.
module sph_step
  use sph_kinds, only: dp
  use sph_errors, only: SPH_OK, SPH_ERR_STATE, SPH_ERR_TIMESTEP, SPH_ERR_MEMORY, set_error
  use sph_config, only: sph_options_t, AV_SWITCH_NONE, AV_SWITCH_MORRIS_MONAGHAN, &
                        AV_SWITCH_CULLEN_DEHNEN, AV_SWITCH_ENTROPY, AV_SWITCH_ENTROPY_NOISE, &
                        AV_SWITCH_ROSSWOG2020, COND_SWITCH_PRICE, BOUNDARY_MIRROR, &
                        VOLUME_PRESSURE, GRADIENT_MATRIX, RECONSTRUCTION_NONE, &
                        SELF_GRAVITY_NONE, SOFTENING_KERNEL, POTENTIAL_NONE
  use sph_kernels, only: kernel_support
  use sph_neighbours, only: cell_grid_t, grid_frame_t, neighbour_list_t, build_grid, &
                            check_search_radius, find_neighbours, reserve_list, wrap_periodic
  use sph_density, only: compute_density
  use sph_hydro, only: compute_forces
  use sph_eos, only: ideal_gas
  use sph_gravity_tree, only: gravity_tree_t, gravity_settings_t, gravity_stats_t, &
                              compute_gravity
  use sph_point_masses, only: sink_state_t, has_point_masses, point_mass_gravity, &
                              sink_gravity, point_mass_time_step, accretion_targets, &
                              accretion_spin, merge_accreted
  use sph_exact_sum, only: exact_sum_t, exact_add, exact_merge, exact_value
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  implicit none
  private

  !> Particle state as seen by the integrator (all arrays belong to the caller).
  type, public :: particle_state_t
    integer :: n = 0
    !> The last `halo` of the n particles are copies of particles that another
    !> process owns (sphcore with MPI): neighbours of the others, drifted with
    !> them, but their density, forces and switches are that process's work.
    integer :: halo = 0
    real(dp), pointer, contiguous :: x(:, :) => null(), v(:, :) => null(), acc(:, :) => null()
    real(dp), pointer, contiguous :: mass(:) => null(), u(:) => null(), dudt(:) => null()
    real(dp), pointer, contiguous :: h(:) => null(), rho(:) => null(), omega(:) => null()
    real(dp), pointer, contiguous :: pressure(:) => null(), sound_speed(:) => null()
    real(dp), pointer, contiguous :: alpha(:) => null(), alpha_u(:) => null()
    real(dp), pointer, contiguous :: divv(:) => null()
    !> Gravitational potential per unit mass (self-gravity, sinks, external).
    real(dp), pointer, contiguous :: potential(:) => null()
    integer, pointer, contiguous :: frozen(:) => null()
  end type particle_state_t

  !> Diagnostics of the last derivative evaluation.
  type, public :: step_info_t
    real(dp) :: dt_courant = 0.0_dp
    real(dp) :: dt_force = 0.0_dp
    !> Free-fall and point-mass orbit criteria (huge without them).
    real(dp) :: dt_gravity = huge(1.0_dp)
    integer :: h_iterations = 0
    !> Gravitational potential energy of the state: self-gravity
    !> sum m Phi_self / 2, gas in the field of point masses and the
    !> external potential, sinks among themselves and in that potential.
    real(dp) :: potential_energy = 0.0_dp
    !> GR accretion radius (sph_sr_step): this process's particles that the
    !> step's drift took inside it, and the energy sum nu (epsilon_kept -
    !> epsilon) the gas they left gave up to keep its entropy (over all
    !> processes, an exact sum).
    integer :: absorbed = 0
    real(dp) :: energy_released = 0.0_dp
  end type step_info_t

  type :: workspace_t
    type(cell_grid_t) :: grid
    real(dp), allocatable :: v_half(:, :), v_pred(:, :)
    real(dp), allocatable :: u_half(:), u_pred(:), divv_old(:)
    real(dp), allocatable :: shear2(:), signal_speed(:), laplacian_u(:), sign_ratio(:)
    real(dp), allocatable :: kappa(:), volume_weight(:), matrix(:, :), velocity_gradient(:, :)
    real(dp), allocatable :: entropy_old(:)  !< u rho^(1 - gamma) at the start of the step
    integer, allocatable :: failure(:)
    ! Self-gravity: the tree, its accelerations, zeta / Omega and the softening lengths.
    type(gravity_tree_t) :: tree
    real(dp), allocatable :: gravity_acc(:, :), zeta(:), softening_lengths(:)
    real(dp), allocatable :: sink_v_half(:, :)
  end type workspace_t

  type(workspace_t), save :: work

  !> What a distributed driver (sphcore with MPI, fortran/mpi_domain.f90)
  !> does at the two points of a derivative evaluation where the processes
  !> must agree.  The core itself knows nothing of processes.
  type, abstract, public :: halo_exchanger_t
  contains
    !> The frame of the whole particle set (its bounds, count and smallest
    !> and largest h) for a grid over this process's particles and halo.
    procedure(frame_hook), deferred :: frame
    !> After the density pass: the owners' new h, rho, Omega, P, c_s, div v
    !> and the per-particle work fields to their halo copies.
    procedure(values_hook), deferred :: exchange_values
    !> Every process learns the first failure of any (status and message),
    !> so that all of them return from the same point.
    procedure(agree_hook), deferred :: agree
    !> Whether `flag` holds on any process (every process gets the answer).
    procedure(any_hook), deferred :: any_process
    !> Self-gravity (acceleration and potential per unit mass) of every
    !> process's first `count` particles from the tree of the whole set:
    !> the same bits as one process; every process returns the status they
    !> agreed on.
    procedure(gravity_hook), deferred :: self_gravity
    !> Exact sums over all processes (each passes its parts, all get the wholes).
    procedure(sum_hook), deferred :: sum_over_processes
  end type halo_exchanger_t

  abstract interface
    subroutine frame_hook(self, opt, s, frame, status, message)
      import :: halo_exchanger_t, sph_options_t, particle_state_t, grid_frame_t
      class(halo_exchanger_t), intent(inout) :: self
      type(sph_options_t), intent(in) :: opt
      type(particle_state_t), intent(in) :: s
      type(grid_frame_t), intent(out) :: frame
      integer, intent(out) :: status
      character(len=*), intent(out) :: message
    end subroutine frame_hook
    subroutine values_hook(self, opt, s, fields, status, message)
      import :: halo_exchanger_t, sph_options_t, particle_state_t, dp
      class(halo_exchanger_t), intent(inout) :: self
      type(sph_options_t), intent(in) :: opt
      type(particle_state_t), intent(inout) :: s
      !> kappa, then the columns of C and of the velocity gradient where kept
      !> per particle: fields(k, a) for particle a.
      real(dp), intent(inout) :: fields(:, :)
      integer, intent(out) :: status
      character(len=*), intent(out) :: message
    end subroutine values_hook
    subroutine agree_hook(self, status, message)
      import :: halo_exchanger_t
      class(halo_exchanger_t), intent(inout) :: self
      integer, intent(inout) :: status
      character(len=*), intent(inout) :: message
    end subroutine agree_hook
    logical function any_hook(self, flag)
      import :: halo_exchanger_t
      class(halo_exchanger_t), intent(inout) :: self
      logical, intent(in) :: flag
    end function any_hook
    subroutine gravity_hook(self, settings, count, x, mass, softening, zeta, acc, potential, &
                            status, message)
      import :: halo_exchanger_t, gravity_settings_t, dp
      class(halo_exchanger_t), intent(inout) :: self
      type(gravity_settings_t), intent(in) :: settings
      integer, intent(in) :: count
      real(dp), intent(in) :: x(:, :), mass(:), softening(:), zeta(:)
      real(dp), intent(inout) :: acc(:, :), potential(:)
      integer, intent(out) :: status
      character(len=*), intent(out) :: message
    end subroutine gravity_hook
    subroutine sum_hook(self, totals)
      import :: halo_exchanger_t, exact_sum_t
      class(halo_exchanger_t), intent(inout) :: self
      type(exact_sum_t), intent(inout) :: totals(:)
    end subroutine sum_hook
  end interface

  !> Cell side of the neighbour grids as a fraction of the search radius of
  !> the smallest h.  Smaller cells fit the search sphere more tightly but
  !> cost more rows per query; with the vectorised distance test
  !> (neighbour_scan.c) 0.7 measured fastest (0.5 before it).
  real(dp), parameter :: cell_fraction = 0.7_dp

  !> Scales of the entropy and noise triggers (av_switch = entropy,
  !> entropy-noise; trigger_alpha).  They are OUR choices, not published
  !> values: the papers whose ideas the triggers follow (Rosswog 2020,
  !> MAGMA2; Rosswog 2015) were available to us only as abstracts.  Measured
  !> with the `best` scheme (largest E over the compressing particles, per
  !> step; median and maximum over the run): sine advection 1D 3.5e-7 /
  !> 2.0e-6, 2D 4.9e-6 / 1.9e-5; Gresho-Chan 4.7e-3 / 7.1e-3; at the shock of
  !> 1D Sod 0.11 / 0.26.  entropy_scale = 0.05 puts Sod's shock at or above
  !> it and, with the quadratic ramp, Gresho's largest violation at
  !> alpha = 0.02 alpha_max.  h |div v| / c_s: sine advection <= 2.5e-4,
  !> Gresho-Chan 0.03-0.05 (the noise the noise trigger is meant to damp).
  real(dp), parameter :: entropy_scale = 0.05_dp
  real(dp), parameter :: noise_scale = 0.05_dp

  public :: check_state, check_time_step, evaluate_derivatives, advance, timestep, evaluate_part
  public :: accrete_gas, grid_frame
  public :: update_switches

  !> Parts of a derivative evaluation that evaluate_part runs alone (benchmarks).
  integer, parameter, public :: PART_NEIGHBOURS = 1, PART_DENSITY = 2, PART_FORCE = 3

contains

  !> Reject initial conditions that cannot be evolved: non-finite values,
  !> m <= 0, h <= 0, u < 0, and (for frozen particles, which keep theirs)
  !> rho <= 0.  The message names the first offending particle.
  subroutine check_state(opt, s, status, message)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: a, nd
    character(len=96) :: text
    status = SPH_OK
    message = ''
    nd = opt%ndim
    do a = 1, s%n
      if (.not. all(ieee_is_finite(s%x(1:nd, a)))) then
        call fail('position is not finite')
      else if (.not. all(ieee_is_finite(s%v(1:nd, a)))) then
        call fail('velocity is not finite')
      else if (.not. (ieee_is_finite(s%mass(a)) .and. s%mass(a) > 0.0_dp)) then
        call fail('mass must be positive and finite')
      else if (.not. (ieee_is_finite(s%u(a)) .and. s%u(a) >= 0.0_dp)) then
        call fail('internal energy must be non-negative and finite')
      else if (.not. (ieee_is_finite(s%h(a)) .and. s%h(a) > 0.0_dp)) then
        call fail('smoothing length must be positive and finite')
      else if (.not. (ieee_is_finite(s%rho(a)) .and. s%rho(a) > 0.0_dp)) then
        call fail('density must be positive and finite')
      else if (.not. (ieee_is_finite(s%alpha(a)) .and. s%alpha(a) >= 0.0_dp)) then
        call fail('alpha must be non-negative and finite')
      end if
      if (status /= SPH_OK) return
    end do
  contains
    subroutine fail(what)
      character(len=*), intent(in) :: what
      write (text, '(a,i0,a)') 'particle ', a, ': '
      call set_error(status, message, SPH_ERR_STATE, trim(text)//' '//what)
    end subroutine fail
  end subroutine check_state

  !> Density (h-rho), equation of state and forces for the current state,
  !> with velocities `v` and energies `u` that may be predicted values.
  !> With `exchanger`, s holds one process's particles and their halo (see
  !> particle_state_t%halo and halo_exchanger_t).
  subroutine evaluate_derivatives(opt, s, sinks, v, u, info, status, message, exchanger)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    type(sink_state_t), intent(inout) :: sinks
    real(dp), intent(in) :: v(:, :), u(:)
    type(step_info_t), intent(out) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    real(dp) :: support, h_max
    integer :: a, first_bad, active
    type(grid_frame_t) :: frame

    call ensure_workspace(opt, s%n, sinks%n, status, message)
    if (status /= SPH_OK) return
    if (s%n == 0 .and. .not. present(exchanger)) then
      ! Point masses alone (an N-body run): gravity only.  (Distributed, a
      ! rank may hold no particle for a while: it goes on with the others.)
      info%h_iterations = 0
      info%dt_courant = huge(1.0_dp)
      info%dt_force = huge(1.0_dp)
      call add_gravity(opt, s, sinks, info, status, message)
      info%dt_gravity = gravity_time_step(opt, s, sinks)
      return
    end if
    support = kernel_support(opt%kernel)
    active = s%n - s%halo
    call grid_frame(opt, s, frame, status, message, exchanger)
    if (status /= SPH_OK) return
    if (frame%count == 0) then
      ! Distributed point masses without gas: every process moves the same sinks.
      info%h_iterations = 0
      info%dt_courant = huge(1.0_dp)
      info%dt_force = huge(1.0_dp)
      call add_gravity(opt, s, sinks, info, status, message, exchanger)
      info%dt_gravity = gravity_time_step(opt, s, sinks)
      return
    end if
    ! Cells of cell_fraction of the density search radius of the smallest h:
    ! a query visits about (2 R h / cell + 1)^(D-1) rows of cells.
    ! Up to the halo exchange a failure ends this block, so that with an
    ! exchanger every process reaches the exchange (and learns of it).
    local_part: block
      call build_grid(work%grid, opt, s%n, s%x, cell_fraction*support*1.1_dp*frame%h_min, &
                      status, message, frame=frame)
      ! pressure_weights may exchange the halo: all processes must get there.
      if (present(exchanger) .and. opt%volume == VOLUME_PRESSURE) &
        call exchanger%agree(status, message)
      if (status /= SPH_OK) exit local_part

      if (opt%volume == VOLUME_PRESSURE) then
        call pressure_weights(opt, s, u, info, status, message, exchanger)
        if (status /= SPH_OK) exit local_part
        call density_pass(work%volume_weight)
      else
        call density_pass(s%mass)
      end if
      if (status /= SPH_OK) exit local_part

      ! The first particle (lowest index) with a bad u, whatever the threads.
      first_bad = huge(1)
      !$omp parallel do schedule(static) reduction(min:first_bad)
      do a = 1, active
        if (u(a) < 0.0_dp .or. .not. ieee_is_finite(u(a))) first_bad = min(first_bad, a)
      end do
      !$omp end parallel do
      if (first_bad /= huge(1)) then
        write (message, '(a,i0,a)') 'particle ', first_bad, &
          ': internal energy became negative or non-finite (time step too large?)'
        status = SPH_ERR_STATE
        exit local_part
      end if
      !$omp parallel do schedule(static)
      do a = 1, s%n
        call ideal_gas(opt%gamma, s%rho(a), u(a), s%pressure(a), s%sound_speed(a))
      end do
      !$omp end parallel do
    end block local_part
    if (present(exchanger)) then
      call exchanger%agree(status, message)
      if (status /= SPH_OK) return
      call exchange_halo_values()
    end if
    if (status /= SPH_OK) return

    ! Rebuild with the converged h for the pair search of the force loop.
    call grid_frame(opt, s, frame, status, message, exchanger)
    if (status /= SPH_OK) return
    call build_grid(work%grid, opt, s%n, s%x, cell_fraction*support*frame%h_min, &
                    status, message, s%h, support, frame=frame)
    h_max = frame%h_max
    if (status == SPH_OK) call check_search_radius(work%grid, support*h_max, status, message)
    if (status == SPH_OK) then
      if (opt%volume == VOLUME_PRESSURE) then
        call force_pass(work%volume_weight)
      else
        call force_pass(s%mass)
      end if
    end if
    ! Gravity's sums span the processes: all of them must get there.
    if (present(exchanger) .and. gravity_spans_processes(opt, sinks)) &
      call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    call add_gravity(opt, s, sinks, info, status, message, exchanger)
    if (status /= SPH_OK) return
    if (any(opt%gravity /= 0.0_dp)) then
      !$omp parallel do schedule(static)
      do a = 1, s%n
        if (s%frozen(a) == 0) s%acc(1:opt%ndim, a) = s%acc(1:opt%ndim, a) + opt%gravity(1:opt%ndim)
      end do
      !$omp end parallel do
    end if
    call timestep(opt, s, info%dt_courant, info%dt_force)
    info%dt_gravity = gravity_time_step(opt, s, sinks)

  contains

    !> kappa, C and the velocity gradient (where kept per particle) travel
    !> together with the fields of s.
    subroutine exchange_halo_values()
      real(dp), allocatable :: fields(:, :)
      integer :: matrix_rows, gradient_rows, k
      matrix_rows = 0
      if (size(work%matrix, 2) == s%n) matrix_rows = size(work%matrix, 1)
      gradient_rows = 0
      if (size(work%velocity_gradient, 2) == s%n) gradient_rows = size(work%velocity_gradient, 1)
      allocate (fields(1 + matrix_rows + gradient_rows, s%n))
      fields(1, :) = work%kappa(1:s%n)
      k = 1
      if (matrix_rows > 0) fields(k + 1:k + matrix_rows, :) = work%matrix(:, 1:s%n)
      k = k + matrix_rows
      if (gradient_rows > 0) fields(k + 1:k + gradient_rows, :) = work%velocity_gradient(:, 1:s%n)
      call exchanger%exchange_values(opt, s, fields, status, message)
      if (status /= SPH_OK) return
      work%kappa(1:s%n) = fields(1, :)
      k = 1
      if (matrix_rows > 0) work%matrix(:, 1:s%n) = fields(k + 1:k + matrix_rows, :)
      k = k + matrix_rows
      if (gradient_rows > 0) work%velocity_gradient(:, 1:s%n) = fields(k + 1:k + gradient_rows, :)
    end subroutine exchange_halo_values

    !> Density with volume weights X (the masses for standard volumes), and
    !> zeta / Omega for kernel-softened self-gravity.
    subroutine density_pass(weight)
      real(dp), intent(in) :: weight(:)
      if (opt%self_gravity /= SELF_GRAVITY_NONE .and. opt%softening == SOFTENING_KERNEL) then
        call compute_density(opt, work%grid, s%n, s%x, v, s%mass, weight, s%frozen, s%h, &
                             s%rho, s%omega, work%kappa, s%divv, work%shear2, work%matrix, &
                             work%velocity_gradient, work%failure, info%h_iterations, &
                             status, message, work%zeta, active=active)
      else
        call compute_density(opt, work%grid, s%n, s%x, v, s%mass, weight, s%frozen, s%h, &
                             s%rho, s%omega, work%kappa, s%divv, work%shear2, work%matrix, &
                             work%velocity_gradient, work%failure, info%h_iterations, &
                             status, message, active=active)
      end if
    end subroutine density_pass

    subroutine force_pass(weight)
      real(dp), intent(in) :: weight(:)
      call compute_forces(opt, work%grid, s%n, s%x, v, s%mass, weight, u, s%h, s%rho, &
                          s%omega, work%kappa, work%matrix, work%velocity_gradient, &
                          s%pressure, s%sound_speed, s%alpha, s%alpha_u, s%divv, s%frozen, &
                          s%acc, s%dudt, work%signal_speed, work%laplacian_u, &
                          work%sign_ratio, active)
    end subroutine force_pass
  end subroutine evaluate_derivatives


  !> Self-gravity by the tree and the gravity of point masses (external
  !> potential, sinks): accelerations of the particles that move, the
  !> potential of every particle and sink, and the potential energy.  The
  !> energy is an exact sum (sph_exact_sum), so it does not depend on the
  !> order in memory, the threads or, with `exchanger`, the processes; with
  !> it the field is that of the whole set's tree (halo_exchanger_t%self_gravity).
  subroutine add_gravity(opt, s, sinks, info, status, message, exchanger)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    type(sink_state_t), intent(inout) :: sinks
    type(step_info_t), intent(inout) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    !> The potential energy (1), then the gas's pull on each sink (4 per sink).
    type(exact_sum_t), allocatable :: sums(:)
    real(dp) :: sink_energy
    integer :: a, active

    status = SPH_OK
    message = ''
    active = s%n - s%halo
    info%potential_energy = 0.0_dp
    s%potential(1:s%n) = 0.0_dp
    sink_energy = 0.0_dp
    allocate (sums(1 + 4*sinks%n))
    if (opt%self_gravity /= SELF_GRAVITY_NONE) then
      if (opt%softening == SOFTENING_KERNEL) then
        call self_gravity(s%h)
      else
        work%softening_lengths(1:s%n) = opt%softening_length
        work%zeta(1:s%n) = 0.0_dp
        call self_gravity(work%softening_lengths)
      end if
      if (status /= SPH_OK) return
    end if
    if (has_point_masses(opt, sinks)) &
      call point_mass_gravity(opt, s%n, active, s%x, s%mass, s%frozen, s%acc, s%potential, &
                              sinks, sums(1), sums(2:))
    if (present(exchanger) .and. gravity_spans_processes(opt, sinks)) &
      call exchanger%sum_over_processes(sums)
    if (sinks%n > 0) call sink_gravity(opt, sinks, sums(2:), sink_energy)
    info%potential_energy = exact_value(sums(1)) + sink_energy

  contains

    !> The tree's field added to the accelerations, and half of sum_a m_a
    !> Phi_a (each pair once, self terms included) to the energy.
    subroutine self_gravity(softening)
      real(dp), intent(in) :: softening(:)
      type(gravity_settings_t) :: settings
      type(gravity_stats_t) :: stats
      type(exact_sum_t) :: thread_energy
      settings = gravity_settings_t(kernel=opt%kernel, constant=opt%gravitational_constant, &
                                    opening_angle=opt%opening_angle)
      if (present(exchanger)) then
        ! Every process returns the status they agreed on.
        call exchanger%self_gravity(settings, active, s%x, s%mass, softening, work%zeta, &
                                    work%gravity_acc, s%potential, status, message)
        if (status /= SPH_OK) return
      else
        if (s%n == 0) return
        call compute_gravity(work%tree, settings, s%n, s%x, s%mass, softening, work%zeta, &
                             work%gravity_acc, s%potential, stats, status, message)
        if (status /= SPH_OK) return
      end if
      !$omp parallel default(shared) private(thread_energy)
      thread_energy = exact_sum_t()
      !$omp do schedule(static)
      do a = 1, active
        if (s%frozen(a) == 0) s%acc(1:3, a) = s%acc(1:3, a) + work%gravity_acc(1:3, a)
        call exact_add(thread_energy, 0.5_dp*s%mass(a)*s%potential(a))
      end do
      !$omp end do
      !$omp critical (self_gravity_energy)
      call exact_merge(sums(1), thread_energy)
      !$omp end critical (self_gravity_energy)
      !$omp end parallel
    end subroutine self_gravity
  end subroutine add_gravity

  !> The frame of the neighbour grids: the whole set's from the exchanger,
  !> or that of s itself (its count and h range; bounds from its particles).
  subroutine grid_frame(opt, s, frame, status, message, exchanger)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    type(grid_frame_t), intent(out) :: frame
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    if (present(exchanger)) then
      call exchanger%frame(opt, s, frame, status, message)
    else
      status = SPH_OK
      message = ''
      frame%given = .false.
      frame%count = s%n
      frame%h_min = minval(s%h(1:s%n))
      frame%h_max = maxval(s%h(1:s%n))
    end if
  end subroutine grid_frame

  !> Whether a derivative evaluation sums gravity over all processes (the
  !> tree of the whole set, the potential energy, the gas's pull on the
  !> sinks): the same on every one (each holds all the sinks).
  pure logical function gravity_spans_processes(opt, sinks)
    type(sph_options_t), intent(in) :: opt
    type(sink_state_t), intent(in) :: sinks
    gravity_spans_processes = opt%self_gravity /= SELF_GRAVITY_NONE .or. &
                              has_point_masses(opt, sinks)
  end function gravity_spans_processes

  !> Accretion onto the sinks (sph_point_masses) after a step: the sums
  !> over the accreted particles are exact, and with `exchanger` taken over
  !> all processes (each holds all the sinks and passes its own particles),
  !> so every process merges the same sinks.
  subroutine accrete_gas(opt, n, x, v, acc, mass, frozen, sinks, accreted, count, status, &
                         message, exchanger)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :), v(:, :), acc(:, :), mass(:)
    integer, intent(in) :: frozen(:)
    type(sink_state_t), intent(inout) :: sinks
    integer, intent(out) :: accreted(:), count
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    type(exact_sum_t), allocatable :: first(:), second(:)
    real(dp), allocatable :: centre(:, :)
    status = SPH_OK
    message = ''
    count = 0
    accreted(1:n) = 0
    if (sinks%n == 0) return
    allocate (first(10*sinks%n), second(6*sinks%n), centre(10, sinks%n))
    call accretion_targets(opt, n, x, v, acc, mass, frozen, sinks, accreted, count, first)
    if (present(exchanger)) call exchanger%sum_over_processes(first)
    call accretion_spin(opt, n, x, v, acc, mass, sinks, accreted, first, centre, second)
    if (present(exchanger)) call exchanger%sum_over_processes(second)
    call merge_accreted(opt, sinks, centre, second)
  end subroutine accrete_gas

  !> The time-step limits of gravity: the free-fall criterion
  !> dt <= free_fall_factor / sqrt(G rho) of every particle that moves (with
  !> self-gravity; t_ff = sqrt(3 pi / (32 G rho)) = 0.54 / sqrt(G rho)), and
  !> the orbits of the sinks (sph_point_masses).  huge() without either.
  real(dp) function gravity_time_step(opt, s, sinks) result(dt)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    type(sink_state_t), intent(in) :: sinks
    real(dp) :: rho_max
    integer :: a
    dt = huge(1.0_dp)
    if (opt%self_gravity /= SELF_GRAVITY_NONE) then
      rho_max = 0.0_dp
      !$omp parallel do schedule(static) reduction(max:rho_max)
      do a = 1, s%n
        if (s%frozen(a) == 0) rho_max = max(rho_max, s%rho(a))
      end do
      !$omp end parallel do
      if (rho_max > 0.0_dp) dt = opt%free_fall_factor/sqrt(opt%gravitational_constant*rho_max)
    end if
    dt = min(dt, point_mass_time_step(opt, sinks))
  end function gravity_time_step

  !> One part of a derivative evaluation alone, on the current state, for
  !> the benchmarks: PART_NEIGHBOURS builds both cell grids and runs both
  !> searches of a step for every particle (the density search with radius
  !> R h_a, the pair search with R max(h_a, h_b)); PART_DENSITY the grid and
  !> the h-rho solve; PART_FORCE the pair grid and the force loop (with the
  !> density, pressure and switches already in the state).  `interactions`
  !> is the number of pairs the force loop visits (pair-search neighbours),
  !> counted by PART_NEIGHBOURS (0 otherwise).  Standard volumes only.
  subroutine evaluate_part(opt, s, part, interactions, status, message)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    integer, intent(in) :: part
    integer(kind=8), intent(out) :: interactions
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    type(neighbour_list_t) :: list
    real(dp) :: support, pos(3)
    integer :: a, visit, iterations

    interactions = 0
    call ensure_workspace(opt, s%n, 0, status, message)
    if (status /= SPH_OK) return
    if (opt%volume == VOLUME_PRESSURE) then
      call set_error(status, message, SPH_ERR_STATE, 'evaluate_part: standard volumes only')
      return
    end if
    support = kernel_support(opt%kernel)
    select case (part)
    case (PART_NEIGHBOURS)
      call build_grid(work%grid, opt, s%n, s%x, cell_fraction*support*1.1_dp*minval(s%h(1:s%n)), &
                      status, message)
      if (status /= SPH_OK) return
      ! Both searches visit the particles in the grid's visit order, as the
      ! density and force loops of a step do.
      !$omp parallel default(shared) private(list, pos, a)
      call reserve_list(list, 256)
      !$omp do schedule(dynamic, 32)
      do visit = 1, s%n
        a = work%grid%visit(visit)
        pos = 0.0_dp
        pos(1:opt%ndim) = s%x(1:opt%ndim, a)
        call find_neighbours(work%grid, pos, support*s%h(a), a, list)
      end do
      !$omp end do
      !$omp end parallel
      call build_pair_grid()
      if (status /= SPH_OK) return
      !$omp parallel default(shared) private(list, pos, a) reduction(+:interactions)
      call reserve_list(list, 512)
      !$omp do schedule(dynamic, 32)
      do visit = 1, s%n
        a = work%grid%visit(visit)
        pos = 0.0_dp
        pos(1:opt%ndim) = s%x(1:opt%ndim, a)
        call find_neighbours(work%grid, pos, 0.0_dp, a, list, h_self=s%h(a), support=support)
        if (s%frozen(a) == 0) interactions = interactions + list%count
      end do
      !$omp end do
      !$omp end parallel
    case (PART_DENSITY)
      call build_grid(work%grid, opt, s%n, s%x, cell_fraction*support*1.1_dp*minval(s%h(1:s%n)), &
                      status, message)
      if (status /= SPH_OK) return
      call compute_density(opt, work%grid, s%n, s%x, s%v, s%mass, s%mass, s%frozen, s%h, &
                           s%rho, s%omega, work%kappa, s%divv, work%shear2, work%matrix, &
                           work%velocity_gradient, work%failure, iterations, status, message)
    case (PART_FORCE)
      call build_pair_grid()
      if (status /= SPH_OK) return
      work%kappa(1:s%n) = s%rho(1:s%n)
      call compute_forces(opt, work%grid, s%n, s%x, s%v, s%mass, s%mass, s%u, s%h, s%rho, &
                          s%omega, work%kappa, work%matrix, work%velocity_gradient, &
                          s%pressure, s%sound_speed, s%alpha, s%alpha_u, s%divv, s%frozen, &
                          s%acc, s%dudt, work%signal_speed, work%laplacian_u, &
                          work%sign_ratio)
    case default
      call set_error(status, message, SPH_ERR_STATE, 'evaluate_part: unknown part')
    end select

  contains

    subroutine build_pair_grid()
      call build_grid(work%grid, opt, s%n, s%x, cell_fraction*support*minval(s%h(1:s%n)), &
                      status, message, s%h, support)
      if (status == SPH_OK) &
        call check_search_radius(work%grid, support*maxval(s%h(1:s%n)), status, message)
    end subroutine build_pair_grid
  end subroutine evaluate_part

  !> Weights X_a = P_a^k of the pressure volume element (Rosswog 2015), from
  !> the pressure of the previous evaluation held in the state, so that X is
  !> fixed while the equations of motion are evaluated.  When a pressure is
  !> not yet positive (initial conditions), it first comes from the standard
  !> density; a particle without pressure (u = 0) is an error, since X = 0
  !> gives it no volume.
  subroutine pressure_weights(opt, s, u, info, status, message, exchanger)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp), intent(in) :: u(:)
    type(step_info_t), intent(inout) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    !> Distributed: the halo's pressures are its owners' (copied with the
    !> halo, or refreshed after the preliminary pass), so X is too.
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    real(dp), allocatable :: no_fields(:, :)
    logical :: preliminary
    integer :: a
    status = SPH_OK
    message = ''
    preliminary = .not. all(s%pressure(1:s%n) > 0.0_dp .and. ieee_is_finite(s%pressure(1:s%n)))
    if (present(exchanger)) preliminary = exchanger%any_process(preliminary)
    if (preliminary) then
      call compute_density(opt, work%grid, s%n, s%x, s%v, s%mass, s%mass, s%frozen, s%h, &
                           s%rho, s%omega, work%kappa, s%divv, work%shear2, work%matrix, &
                           work%velocity_gradient, work%failure, info%h_iterations, &
                           status, message, active=s%n - s%halo)
      if (status == SPH_OK) call ideal_gas(opt%gamma, s%rho(1:s%n), u(1:s%n), &
                                           s%pressure(1:s%n), s%sound_speed(1:s%n))
      if (present(exchanger)) then
        call exchanger%agree(status, message)
        if (status /= SPH_OK) return
        allocate (no_fields(0, s%n))
        call exchanger%exchange_values(opt, s, no_fields, status, message)
      end if
      if (status /= SPH_OK) return
    end if
    do a = 1, s%n
      if (.not. (s%pressure(a) > 0.0_dp .and. ieee_is_finite(s%pressure(a)))) then
        write (message, '(a,i0,a)') 'particle ', a, &
          ': pressure volume elements need a positive pressure (u > 0)'
        status = SPH_ERR_STATE
        return
      end if
      work%volume_weight(a) = s%pressure(a)**opt%volume_exponent
    end do
  end subroutine pressure_weights


  !> Courant condition dt = C h / v_sig (Monaghan 1997; v_sig as in
  !> Cullen & Dehnen 2010, eq. 13, about c_s in smooth flow) and force criterion
  !> dt = C_f sqrt(h / |a|), minimised over the particles that move.  The
  !> force criterion also bounds the fractional cooling per step,
  !> dt = C_f u / |du/dt| where du/dt < 0, so that u stays positive in
  !> adiabatic expansion into vacuum.
  subroutine timestep(opt, s, dt_courant, dt_force)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    real(dp), intent(out) :: dt_courant, dt_force
    real(dp) :: acc_norm
    integer :: a
    dt_courant = huge(1.0_dp)
    dt_force = huge(1.0_dp)
    ! min is exact and associative: the same result for any thread count.
    !$omp parallel do schedule(static) private(acc_norm) reduction(min:dt_courant, dt_force)
    do a = 1, s%n - s%halo
      if (s%frozen(a) /= 0) cycle
      if (work%signal_speed(a) > 0.0_dp) &
        dt_courant = min(dt_courant, opt%courant*s%h(a)/work%signal_speed(a))
      acc_norm = norm2(s%acc(1:opt%ndim, a))
      if (acc_norm > 0.0_dp) dt_force = min(dt_force, opt%force_factor*sqrt(s%h(a)/acc_norm))
      if (s%dudt(a) < 0.0_dp) dt_force = min(dt_force, opt%force_factor*s%u(a)/(-s%dudt(a)))
    end do
    !$omp end parallel do
  end subroutine timestep

  !> A step must be finite and at least dt_min (a collapsed step is an error).
  subroutine check_time_step(opt, dt, status, message)
    type(sph_options_t), intent(in) :: opt
    real(dp), intent(in) :: dt
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    status = SPH_OK
    message = ''
    if (.not. (ieee_is_finite(dt) .and. dt >= opt%dt_min)) then
      write (message, '(a,es10.3,a,es10.3)') 'time step collapsed: dt = ', dt, &
        ' is below dt_min = ', opt%dt_min
      status = SPH_ERR_TIMESTEP
    end if
  end subroutine check_time_step

  !> One kick-drift-kick step of length dt.  Forces at the new positions use
  !> velocities and energies predicted to the end of the step, as in PHANTOM
  !> (Price et al. 2018, eqs. 69-72); the second kick then corrects them.
  !> On return acc and dudt belong to the new state, and the switches have
  !> been advanced.
  !> With `exchanger`, s holds one process's particles and their halo: the
  !> halo drifts with the rest (bit for bit as its owners do), the density
  !> and forces are those of the owned particles.
  subroutine advance(opt, s, sinks, dt, info, status, message, exchanger)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    type(sink_state_t), intent(inout) :: sinks
    real(dp), intent(in) :: dt
    type(step_info_t), intent(out) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    integer :: a, nd, first_bad

    call check_time_step(opt, dt, status, message)
    if (status == SPH_OK) call ensure_workspace(opt, s%n, sinks%n, status, message)
    if (present(exchanger)) call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    nd = opt%ndim
    ! Sinks: the same kick and drift (they feel gravity only); the couple of
    ! the last accretions acts on the spin over this first half kick.
    do a = 1, sinks%n
      work%sink_v_half(1:nd, a) = sinks%v(1:nd, a) + 0.5_dp*dt*sinks%acc(1:nd, a)
      sinks%x(1:nd, a) = sinks%x(1:nd, a) + dt*work%sink_v_half(1:nd, a)
      sinks%spin(:, a) = sinks%spin(:, a) + 0.5_dp*dt*sinks%torque(:, a)
      sinks%torque(:, a) = 0.0_dp
    end do

    ! Particle-by-particle updates: threads change nothing but the speed.
    !$omp parallel do schedule(static)
    do a = 1, s%n
      if (s%frozen(a) /= 0) then
        ! Boundary particles keep their state and move with their own
        ! velocity (at rest for a wall, with the flow for in- or outflow).
        work%v_half(1:nd, a) = s%v(1:nd, a)
        work%u_half(a) = s%u(a)
        work%v_pred(1:nd, a) = s%v(1:nd, a)
        work%u_pred(a) = s%u(a)
        s%x(1:nd, a) = s%x(1:nd, a) + dt*s%v(1:nd, a)
        cycle
      end if
      work%v_half(1:nd, a) = s%v(1:nd, a) + 0.5_dp*dt*s%acc(1:nd, a)
      work%u_half(a) = s%u(a) + 0.5_dp*dt*s%dudt(a)
      s%x(1:nd, a) = s%x(1:nd, a) + dt*work%v_half(1:nd, a)
    end do
    !$omp end parallel do
    call reflect_at_walls(opt, s%n, s%x, work%v_half, s%frozen)
    call wrap_periodic(opt, s%n, s%x)
    !$omp parallel do schedule(static)
    do a = 1, s%n
      if (s%frozen(a) /= 0) cycle
      work%v_pred(1:nd, a) = work%v_half(1:nd, a) + 0.5_dp*dt*s%acc(1:nd, a)
      work%u_pred(a) = work%u_half(a) + 0.5_dp*dt*s%dudt(a)
      ! Starting guess for the h-rho iteration from dh/dt = -h/(D rho) drho/dt
      ! = h div v / D; only the iteration count depends on it.
      s%h(a) = s%h(a)*exp(dt*s%divv(a)/nd)
    end do
    !$omp end parallel do

    work%divv_old(1:s%n) = s%divv(1:s%n)
    if (entropy_trigger(opt)) then
      ! K / (gamma - 1) = u rho^(1 - gamma) of the state at the start of the step
      ! (x moved, but u and rho are still those of the start).
      !$omp parallel do schedule(static)
      do a = 1, s%n
        work%entropy_old(a) = s%u(a)*s%rho(a)**(1.0_dp - opt%gamma)
      end do
      !$omp end parallel do
    end if
    call evaluate_derivatives(opt, s, sinks, work%v_pred, work%u_pred, info, status, message, &
                              exchanger)
    if (status /= SPH_OK) return
    do a = 1, sinks%n
      sinks%v(1:nd, a) = work%sink_v_half(1:nd, a) + 0.5_dp*dt*sinks%acc(1:nd, a)
    end do

    ! The first particle (lowest index) with a negative u, whatever the threads.
    first_bad = huge(1)
    !$omp parallel do schedule(static) reduction(min:first_bad)
    do a = 1, s%n - s%halo
      if (s%frozen(a) /= 0) cycle
      s%v(1:nd, a) = work%v_half(1:nd, a) + 0.5_dp*dt*s%acc(1:nd, a)
      s%u(a) = work%u_half(a) + 0.5_dp*dt*s%dudt(a)
      if (s%u(a) < 0.0_dp) first_bad = min(first_bad, a)
    end do
    !$omp end parallel do
    if (first_bad /= huge(1)) then
      write (message, '(a,i0,a)') 'particle ', first_bad, &
        ': internal energy became negative (time step too large?)'
      status = SPH_ERR_STATE
      return
    end if
    call update_switches(opt, s, dt, work%divv_old, work%shear2, work%sign_ratio, &
                         work%laplacian_u)
    ! Time-step limits of the corrected state.
    call timestep(opt, s, info%dt_courant, info%dt_force)
  end subroutine advance

  !> A particle that crossed a mirror wall is reflected back (specularly).
  subroutine reflect_at_walls(opt, n, x, v, frozen)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: n
    real(dp), intent(inout) :: x(:, :), v(:, :)
    integer, intent(in) :: frozen(:)
    integer :: axis, a
    do axis = 1, opt%ndim
      if (opt%boundary(axis) /= BOUNDARY_MIRROR) cycle
      !$omp parallel do schedule(static)
      do a = 1, n
        if (frozen(a) /= 0) cycle
        if (x(axis, a) < opt%lower(axis)) then
          x(axis, a) = 2.0_dp*opt%lower(axis) - x(axis, a)
          v(axis, a) = -v(axis, a)
        else if (x(axis, a) > opt%upper(axis)) then
          x(axis, a) = 2.0_dp*opt%upper(axis) - x(axis, a)
          v(axis, a) = -v(axis, a)
        end if
      end do
      !$omp end parallel do
    end do
  end subroutine reflect_at_walls

  !> Advance the per-particle viscosity and conductivity coefficients
  !> (also called by sph_sr_step with its own work arrays).  `divv_old` is
  !> div v before the step, `shear2` the squared shear of the density pass,
  !> `sign_ratio` R_a of Cullen & Dehnen (2010, eq. 17) and `laplacian_u`
  !> the Brookshaw Laplacian of u of the force pass.  Linear relaxation
  !> equations are integrated exactly over dt, so the update is stable for
  !> any step.
  subroutine update_switches(opt, s, dt, divv_old, shear2, sign_ratio, laplacian_u)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp), intent(in) :: dt
    real(dp), intent(in) :: divv_old(:), shear2(:), sign_ratio(:), laplacian_u(:)
    real(dp) :: tau, source, rate, equilibrium, limiter, div_term, ddivv_dt, a_cd, alpha_local
    integer :: a

    !$omp parallel do schedule(static) &
    !$omp private(tau, source, rate, equilibrium, limiter, div_term, ddivv_dt, a_cd, alpha_local)
    do a = 1, s%n - s%halo
      if (s%frozen(a) /= 0) cycle
      select case (opt%av_switch)
      case (AV_SWITCH_MORRIS_MONAGHAN)
        ! Morris & Monaghan (1997): d alpha/dt = -(alpha - alpha_min)/tau + S,
        ! with S = max(-div v, 0) (alpha_max - alpha) (Rosswog et al. 2000).
        tau = s%h(a)/(opt%av_decay*s%sound_speed(a))
        source = max(-s%divv(a), 0.0_dp)
        rate = 1.0_dp/tau + source
        equilibrium = (opt%alpha_min/tau + source*opt%alpha_max)/rate
        s%alpha(a) = equilibrium + (s%alpha(a) - equilibrium)*exp(-rate*dt)
      case (AV_SWITCH_CULLEN_DEHNEN, AV_SWITCH_ENTROPY, AV_SWITCH_ENTROPY_NOISE)
        ! Cullen & Dehnen (2010), eqs. 13-18, in the form of Price et al.
        ! (2018), eqs. 44-47: alpha_loc = alpha_max h^2 A / (c_s^2 + h^2 A),
        ! A = xi max(-d(div v)/dt, 0) with xi limiting against shear; the
        ! rate of compression is differenced between steps.  alpha rises to
        ! alpha_loc at once and decays towards it over tau = h / (av_decay c_s).
        ddivv_dt = (s%divv(a) - divv_old(a))/dt
        div_term = (2.0_dp*(1.0_dp - sign_ratio(a))**4*s%divv(a))**2
        limiter = 0.0_dp
        if (div_term + shear2(a) > 0.0_dp) limiter = div_term/(div_term + shear2(a))
        a_cd = limiter*max(-ddivv_dt, 0.0_dp)
        alpha_local = opt%alpha_max*s%h(a)**2*a_cd &
                      /(s%sound_speed(a)**2 + s%h(a)**2*a_cd)
        if (opt%av_switch /= AV_SWITCH_CULLEN_DEHNEN) &
          alpha_local = max(alpha_local, trigger_alpha(opt, s, a, dt))
        alpha_local = max(alpha_local, opt%alpha_min)
        if (alpha_local >= s%alpha(a)) then
          s%alpha(a) = alpha_local
        else
          tau = s%h(a)/(opt%av_decay*s%sound_speed(a))
          s%alpha(a) = alpha_local + (s%alpha(a) - alpha_local)*exp(-dt/tau)
        end if
      case (AV_SWITCH_ROSSWOG2020)
        ! Rosswog (2020, ApJ 898, 60): alpha rises at once to what the entropy
        ! violation asks for, and otherwise decays towards alpha_min,
        ! d alpha / dt = -(alpha - alpha_min) / (30 tau), tau = h / c_s
        ! (integrated exactly over the step).
        if (s%sound_speed(a) > 0.0_dp) then
          tau = s%h(a)/s%sound_speed(a)
          alpha_local = published_entropy_alpha(opt, s, a, dt, tau)
          if (alpha_local >= s%alpha(a)) then
            s%alpha(a) = alpha_local
          else
            s%alpha(a) = opt%alpha_min + (s%alpha(a) - opt%alpha_min)*exp(-dt/(30.0_dp*tau))
          end if
        end if
      case default
        continue
      end select

      if (opt%cond_switch == COND_SWITCH_PRICE) then
        ! Price (2008), eq. 30: d alpha_u/dt = h |lap u| / sqrt(u) - alpha_u / tau.
        tau = s%h(a)/(opt%av_decay*s%sound_speed(a))
        source = 0.0_dp
        if (s%u(a) > 0.0_dp) source = s%h(a)*abs(laplacian_u(a))/sqrt(s%u(a))
        s%alpha_u(a) = min(source*tau + (s%alpha_u(a) - source*tau)*exp(-dt/tau), opt%alpha_u)
      end if
    end do
    !$omp end parallel do
  end subroutine update_switches

  !> The local viscosity coefficient that the entropy trigger (and, for
  !> av_switch = entropy-noise, the noise trigger) asks for at particle a
  !> after a step of length dt; update_switches takes the larger of it and
  !> the Cullen & Dehnen value.  Both are OUR variants, after ideas of
  !> Rosswog, not the published formulae (whose coefficients were not
  !> available to us):
  !>
  !> * entropy, after the idea of Rosswog (2020, MAGMA2) that the violation
  !>   of entropy conservation measures the need for dissipation: in smooth
  !>   adiabatic flow K = P / rho^gamma of a particle is constant, so with
  !>   E_a = |K_a(t + dt) - K_a(t)| / K_a(t) * h_a / (c_a dt), the relative
  !>   change of K per sound-crossing time of a smoothing length,
  !>   alpha_S = alpha_max min(1, (E_a / entropy_scale)^2) (quadratic, so
  !>   that small violations, e.g. of the time integration, ask for almost
  !>   nothing), for compressing
  !>   particles (div v < 0) only: the viscosity acts on approaching pairs,
  !>   and conductivity, which changes K on purpose at contacts, does not
  !>   compress;
  !> * noise, after the idea of Rosswog (2015) that particle noise shows as
  !>   neighbours whose velocity divergences have mixed signs, unlike a
  !>   coherent compression: with the Cullen & Dehnen (2010, eq. 17) ratio
  !>   R_a = sum_b sign(div v_b) m_b W_ab / rho_a (+-1 when all agree),
  !>   N_a = (1 - |R_a|) h_a |div v_a| / c_a and
  !>   alpha_N = alpha_max min(1, (N_a / noise_scale)^2).
  !>
  !> Depends on particle a alone: the same for any number of threads.
  pure real(dp) function trigger_alpha(opt, s, a, dt) result(alpha_t)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    integer, intent(in) :: a
    real(dp), intent(in) :: dt
    real(dp) :: violation, noise
    alpha_t = 0.0_dp
    if (.not. s%sound_speed(a) > 0.0_dp) return
    if (work%entropy_old(a) > 0.0_dp .and. s%divv(a) < 0.0_dp) then
      violation = relative_entropy_change(opt, s, a)*s%h(a)/(s%sound_speed(a)*dt)
      alpha_t = opt%alpha_max*min(1.0_dp, (violation/entropy_scale)**2)
    end if
    if (opt%av_switch == AV_SWITCH_ENTROPY_NOISE) then
      noise = max(0.0_dp, 1.0_dp - abs(work%sign_ratio(a)))*s%h(a)*abs(s%divv(a)) &
              /s%sound_speed(a)
      alpha_t = max(alpha_t, opt%alpha_max*min(1.0_dp, (noise/noise_scale)**2))
    end if
  end function trigger_alpha

  !> The viscosity coefficient that the entropy trigger of Rosswog (2020,
  !> ApJ 898, 60) asks for at particle a after a step of length dt: with the
  !> violation of entropy conservation over the step,
  !> E = |K(t + dt) - K(t)| / K(t) * tau / dt (K = P / rho^gamma, here
  !> u rho^(1 - gamma), which has the same relative change), and
  !> x = (ln E - ln 1e-4) / (ln 5e-2 - ln 1e-4) clipped to [0, 1],
  !> alpha = alpha_max (6 x^5 - 15 x^4 + 10 x^3).  The two thresholds are
  !> the paper's (as in PySPH's MAGMA2 scheme, pysph.sph.gas_dynamics.magma2).
  pure real(dp) function published_entropy_alpha(opt, s, a, dt, tau) result(alpha_t)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    integer, intent(in) :: a
    real(dp), intent(in) :: dt, tau
    real(dp), parameter :: log_low = log(1.0e-4_dp), log_high = log(5.0e-2_dp)
    real(dp) :: violation, x
    alpha_t = 0.0_dp
    if (.not. work%entropy_old(a) > 0.0_dp) return
    violation = relative_entropy_change(opt, s, a)*tau/dt
    if (.not. violation > 0.0_dp) return
    x = min(max((log(violation) - log_low)/(log_high - log_low), 0.0_dp), 1.0_dp)
    alpha_t = opt%alpha_max*x**3*(10.0_dp + x*(6.0_dp*x - 15.0_dp))
  end function published_entropy_alpha

  !> |K_a - K_a(start)| / K_a(start) of the step, K = u rho^(1 - gamma) (the
  !> relative change of P / rho^gamma); needs work%entropy_old(a) > 0.
  pure real(dp) function relative_entropy_change(opt, s, a)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    integer, intent(in) :: a
    relative_entropy_change = abs(s%u(a)*s%rho(a)**(1.0_dp - opt%gamma) - work%entropy_old(a)) &
                              /work%entropy_old(a)
  end function relative_entropy_change

  !> Work arrays for n particles; C and the velocity gradient are kept per
  !> particle only when the options use them (one column otherwise), the
  !> volume weights only for pressure volumes.
  subroutine ensure_workspace(opt, n, sink_count, status, message)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: n, sink_count
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: alloc_stat, ndim, matrix_columns, gradient_columns, weight_count, entropy_count
    integer :: gravity_count
    status = SPH_OK
    message = ''
    ndim = opt%ndim
    ! Sinks (their half-step velocities), and self-gravity's arrays.
    if (allocated(work%sink_v_half)) then
      if (size(work%sink_v_half, 2) /= sink_count .or. size(work%sink_v_half, 1) /= ndim) &
        deallocate (work%sink_v_half)
    end if
    if (.not. allocated(work%sink_v_half)) allocate (work%sink_v_half(ndim, sink_count))
    gravity_count = 1
    if (opt%self_gravity /= SELF_GRAVITY_NONE) gravity_count = n
    if (allocated(work%zeta)) then
      if (size(work%zeta) /= gravity_count) deallocate (work%zeta, work%gravity_acc, &
                                                         work%softening_lengths)
    end if
    if (.not. allocated(work%zeta)) then
      allocate (work%zeta(gravity_count), work%gravity_acc(3, gravity_count), &
                work%softening_lengths(gravity_count), stat=alloc_stat)
      if (alloc_stat /= 0) then
        call set_error(status, message, SPH_ERR_MEMORY, 'cannot allocate the gravity workspace')
        return
      end if
      work%zeta = 0.0_dp
    end if
    matrix_columns = 1
    if (opt%gradient == GRADIENT_MATRIX) matrix_columns = n
    gradient_columns = 1
    if (opt%reconstruction /= RECONSTRUCTION_NONE) gradient_columns = n
    weight_count = 1
    if (opt%volume == VOLUME_PRESSURE) weight_count = n
    entropy_count = 1
    if (entropy_trigger(opt)) entropy_count = n
    if (allocated(work%u_half)) then
      if (size(work%u_half) == n .and. size(work%v_half, 1) == ndim &
          .and. size(work%matrix, 2) == matrix_columns &
          .and. size(work%velocity_gradient, 2) == gradient_columns &
          .and. size(work%volume_weight) == weight_count &
          .and. size(work%entropy_old) == entropy_count) return
      deallocate (work%v_half, work%v_pred, work%u_half, work%u_pred, work%divv_old, &
                  work%shear2, work%signal_speed, work%laplacian_u, work%sign_ratio, &
                  work%kappa, work%volume_weight, work%matrix, work%velocity_gradient, &
                  work%entropy_old, work%failure)
    end if
    allocate (work%v_half(ndim, n), work%v_pred(ndim, n), work%u_half(n), work%u_pred(n), &
              work%divv_old(n), work%shear2(n), work%signal_speed(n), work%laplacian_u(n), &
              work%sign_ratio(n), work%kappa(n), work%volume_weight(weight_count), &
              work%matrix(ndim*ndim, matrix_columns), &
              work%velocity_gradient(ndim*ndim, gradient_columns), &
              work%entropy_old(entropy_count), work%failure(n), stat=alloc_stat)
    if (alloc_stat /= 0) then
      call set_error(status, message, SPH_ERR_MEMORY, 'cannot allocate the step workspace')
      return
    end if
    work%divv_old = 0.0_dp
    work%entropy_old = 0.0_dp
  end subroutine ensure_workspace

  !> Whether the viscosity switch needs the entropic function of the step's start.
  pure logical function entropy_trigger(opt)
    type(sph_options_t), intent(in) :: opt
    entropy_trigger = opt%av_switch == AV_SWITCH_ENTROPY .or. &
                      opt%av_switch == AV_SWITCH_ENTROPY_NOISE .or. &
                      opt%av_switch == AV_SWITCH_ROSSWOG2020
  end function entropy_trigger
end module sph_step
