!> Special-relativistic SPH: evaluation of the rates and the kick-drift-kick
!> leapfrog of the evolved variables S (canonical momentum per baryon) and
!> epsilon (canonical energy per baryon), with the primitives recovered
!> from (S, epsilon, N) at every evaluation (sph_sr_primitives).
!>
!> The particle state is the Newtonian one reinterpreted (sph_step's
!> particle_state_t): `mass` holds the baryon numbers nu, `rho` the
!> computing-frame density N, `v`, `u` and `pressure` the primitives
!> (u and P in the rest frame), `sound_speed` the relativistic one, `acc`
!> dS/dt and `dudt` deps/dt.  S and epsilon are separate arrays of the
!> caller.  Frozen particles keep v, u and N and move with v.
!>
!> General relativity on a fixed metric (physics = general-relativistic,
!> seed lecture eqs. 226-231; Liptai & Price 2019, MNRAS 485, 819, eqs. 30-33)
!> is this step with three changes: S_i, epsilon and the primitives are
!> converted with the metric at each particle's position (sph_gr_primitives),
!> dS_i/dt gains the metric's source term (add_metric_source; the metrics are
!> static, so epsilon has none), and the first kick and the drift, where the
!> metric enters, are implicit per particle (metric_kick_drift: the
!> generalised leapfrog, symplectic for geodesics).  The pair terms are the SR ones with sqrt(-g) P in
!> place of P, and sqrt(-g) = 1 for every metric of sph_metric, so they are
!> the SR terms unchanged, N being N* = sqrt(-g) Theta n.  The dissipation is
!> the SR one in the coordinate velocities, which is it exactly in flat space.
!> With energy_variable = entropy (GR gas) the thermal variable of the step
!> is K = P / n^Gamma instead of epsilon (as PHANTOM's GR; Liptai & Price
!> 2019, sec. 2.5): K_n is taken from the state (u, N*, Theta) at the start of
!> each step, kicked with dK/dt (zero without dissipation; entropy_rates) in
!> place of epsilon, and every recovery is from (S_i, K, N*)
!> (gr_recover_entropy), which returns epsilon: `energy` holds epsilon before
!> and after a step (K in between).  Any S_i with K >= 0 is a state, so the
!> half kick at fixed x of cold gas on an orbit, which in Kerr-Schild
!> coordinates moves S_i off the orbit's shell by O(dt Omega S_r), no longer
!> has to keep epsilon^2 - S^2 above 1 (with epsilon, u = 1e-6 gas on a circle
!> at r = 10 was held to dt = 6e-5, a Courant step being 0.15).
!> With test_particles the particles are dust on geodesics: no density or
!> pair pass, S_i changes by the source term alone and epsilon = -U_0 is
!> recomputed from S_i and x after every step (its drift is the integrator's
!> energy error).
!>
!> With an exchanger (sphcore over MPI ranks) the state holds one process's
!> particles and a halo of copies of the others' (particle_state_t%halo), as
!> in sph_step: the halo kicks, drifts and recovers its primitives exactly as
!> its owners do, the density pass refreshes its N, Omega and h from them,
!> and rates and time-step limits are this process's particles' only.
!>
!> Work arrays live in a module workspace allocated once and reused.
module sph_sr_step
  use sph_kinds, only: dp
  use sph_errors, only: SPH_OK, SPH_ERR_STATE, SPH_ERR_INPUT, &
                        SPH_ERR_MEMORY, SPH_ERR_CONVERGENCE, set_error
  use sph_config, only: sph_options_t, BOUNDARY_MIRROR, BOUNDARY_PERIODIC, &
                        PHYSICS_SPECIAL_RELATIVISTIC, &
                        PHYSICS_GENERAL_RELATIVISTIC, ENERGY_VARIABLE_ENTROPY
  use sph_kernels, only: kernel_support
  use sph_neighbours, only: cell_grid_t, grid_frame_t, build_grid, check_search_radius, &
                            wrap_periodic
  use sph_density, only: compute_density
  use sph_step, only: particle_state_t, step_info_t, halo_exchanger_t, check_state, &
                      check_time_step, update_switches, grid_frame
  use sph_sr_hydro, only: compute_sr_forces
  use sph_sr_primitives, only: sr_conserved, sr_recover, sr_sound_speed, RECOVER_OK, &
                               RECOVER_NOT_FINITE, RECOVER_DENSITY, RECOVER_UNPHYSICAL
  use sph_metric, only: metric_t, is_curved, metric_at, metric_derivatives, &
                        spheroidal_radius
  use sph_gr_primitives, only: gr_conserved, gr_recover, gr_recover_entropy, &
                               geodesic_velocity, generalised_lorentz, RECOVER_SPACELIKE
  use sph_exact_sum, only: exact_sum_t, exact_add, exact_value
  implicit none
  private

  public :: sr_initialise, sr_advance, sr_rates, sr_recover_all, background_metric

  type :: sr_workspace_t
    type(cell_grid_t) :: grid
    real(dp), allocatable :: s_half(:, :), v_half(:, :)
    ! GR, within a step: the hydrodynamic part of dS/dt (split_rates) and the
    ! metric's source at (x_n+1, S_n+1/2) (metric_kick_drift).
    real(dp), allocatable :: hydro_acc(:, :), metric_end(:, :)
    real(dp), allocatable :: eps_half(:), u_half(:), p_half(:), n_half(:)
    real(dp), allocatable :: lorentz(:), enthalpy(:), signal_speed(:), shear2(:)
    real(dp), allocatable :: kappa(:), matrix(:, :), velocity_gradient(:, :)
    ! For the Cullen & Dehnen and Price switches (sph_step's update_switches).
    real(dp), allocatable :: divv_old(:), laplacian_u(:), sign_ratio(:)
    ! sr_rates keeping the entropy, and the entropy variable: K and Theta of
    ! the state on entry; dN/dt of the force pass (entropy_rates).
    real(dp), allocatable :: entropy(:), theta_guess(:), density_rate(:)
    integer, allocatable :: failure(:)
    ! The accretion radius within a step: whether a particle's kernel reached
    ! an absorbed one (1) or not, and epsilon recovered at fixed K.
    real(dp), allocatable :: near_absorbed(:), eps_kept(:)
  end type sr_workspace_t

  type(sr_workspace_t), save :: work

  !> What local_state needs of the metric at one point.
  type :: metric_point_t
    real(dp) :: g_inverse(0:3, 0:3), sqrt_minus_g, dg(0:3, 0:3, 3)
    logical :: curved
  end type metric_point_t

  !> The implicit kick or drift of the GR step did not converge.
  integer, parameter :: RECOVER_NO_CONVERGENCE_KICK = 101
  !> A gas particle's coordinate speed reached 1 (see recover_range).
  integer, parameter :: RECOVER_COORDINATE_SPEED = 102

contains

  !> Initial conditions: check them, sum N, set S and epsilon from the
  !> primitives (v, u) and N, and evaluate the rates and time-step limits.
  subroutine sr_initialise(opt, s, momentum, energy, info, status, message, exchanger)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp), intent(inout) :: momentum(:, :), energy(:)
    type(step_info_t), intent(out) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    integer :: a, nd, failure, active
    character(len=120) :: text
    logical :: general

    info = step_info_t()
    if (opt%physics /= PHYSICS_SPECIAL_RELATIVISTIC .and. &
        opt%physics /= PHYSICS_GENERAL_RELATIVISTIC) then
      call set_error(status, message, SPH_ERR_INPUT, &
                     'the relativistic entry points need relativistic physics')
      return
    end if
    general = opt%physics == PHYSICS_GENERAL_RELATIVISTIC
    nd = opt%ndim
    active = s%n - s%halo
    ! Local checks end this block; with an exchanger all processes then agree.
    local_checks: block
      call check_state(opt, s, status, message)
      if (status /= SPH_OK) exit local_checks
      do a = 1, active
        if (general) then
          if (opt%test_particles .and. s%u(a) /= 0.0_dp) then
            write (text, '(a,i0,a)') 'particle ', a, ': test particles are dust and need u = 0'
            call set_error(status, message, SPH_ERR_STATE, trim(text))
            exit local_checks
          end if
        else if (.not. norm2(s%v(1:nd, a)) < 1.0_dp) then
          write (text, '(a,i0,a)') 'particle ', a, ': |v| must be below the speed of light (1)'
          call set_error(status, message, SPH_ERR_STATE, trim(text))
          exit local_checks
        end if
      end do
      call ensure_workspace(s%n, nd, status, message)
    end block local_checks
    if (present(exchanger)) call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    if (.not. opt%test_particles) then
      call density_pass(opt, s, s%v, info, status, message, exchanger)
      if (status /= SPH_OK) return
    end if
    ! S and epsilon of every particle, the halo's too (from the same v, u, N).
    conserved_values: do a = 1, s%n
      if (general) then
        call metric_conserved(opt, nd, s%x(:, a), s%v(:, a), s%u(a), s%rho(a), &
                              momentum(:, a), energy(a), work%lorentz(a), failure)
        if (a > active .or. status /= SPH_OK) cycle conserved_values
        if (failure /= RECOVER_OK) then
          write (text, '(a,i0,a)') 'particle ', a, ': its velocity is not timelike in the '// &
            'metric (faster than light there)'
          call set_error(status, message, SPH_ERR_STATE, trim(text))
        else if (.not. opt%test_particles .and. .not. norm2(s%v(1:nd, a)) < 1.0_dp) then
          call recovery_error(a, RECOVER_COORDINATE_SPEED, status, message)
        end if
      else
        call sr_conserved(nd, opt%gamma, s%v(:, a), s%u(a), s%rho(a), momentum(:, a), &
                          energy(a), work%lorentz(a))
      end if
    end do conserved_values
    if (present(exchanger)) call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    call primitive_extras(opt, s)
    call force_pass(opt, s, status, message, exchanger)
    if (status /= SPH_OK) return
    call sr_timestep(opt, s, momentum, energy, info%dt_courant, info%dt_force)
  end subroutine sr_initialise

  !> One kick-drift-kick step of length dt.  The drift uses the velocity
  !> recovered from the half-step S and epsilon with N predicted to the half
  !> step by the continuity equation, dN/dt = -N div v; the rates at the new
  !> positions use S, epsilon predicted to the end of the step, and the
  !> second kick corrects them (as sph_step does for v and u).
  subroutine sr_advance(opt, s, momentum, energy, dt, info, status, message, exchanger)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp), intent(inout) :: momentum(:, :), energy(:)
    real(dp), intent(in) :: dt
    type(step_info_t), intent(out) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    type(particle_state_t) :: evaluated
    type(exact_sum_t) :: released(1)
    integer, allocatable :: absorbed(:)
    ! With an accretion radius: the baryon numbers and frozen flags the
    ! evaluation sees (absorb_after_drift), local to this step.
    real(dp), allocatable, target :: nu(:)
    integer, allocatable, target :: excluded(:)
    integer :: a, nd, axis
    logical :: general, entropy, accreting

    info = step_info_t()
    call check_time_step(opt, dt, status, message)
    if (status == SPH_OK) call ensure_workspace(s%n, opt%ndim, status, message)
    if (present(exchanger)) call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    nd = opt%ndim
    general = opt%physics == PHYSICS_GENERAL_RELATIVISTIC
    ! The entropy variable: K_n from the state; eps_half then holds K (and
    ! `energy` the predicted K until recover_range turns it into epsilon).
    entropy = opt%energy_variable == ENERGY_VARIABLE_ENTROPY
    ! Gas with epsilon as its energy variable leaves through the accretion
    ! radius within the step (absorb_after_drift).  With the entropy variable
    ! the caller removes it after the step and has the rates evaluated again
    ! (sr_rates): the energy the gas left gives up then is the difference of
    ! two recoveries at fixed K, which needs N* with and without the absorbed.
    ! Test particles have no pair terms: the caller removes them.
    accreting = general .and. opt%accretion_radius > 0.0_dp .and. &
                .not. (opt%test_particles .or. entropy)
    ! K_n is also what the gas next to an absorbed particle keeps.
    if (entropy .or. accreting) call store_entropy(opt, s)

    do a = 1, s%n
      if (s%frozen(a) /= 0) then
        work%v_half(1:nd, a) = s%v(1:nd, a)
        work%s_half(1:nd, a) = momentum(1:nd, a)
        work%eps_half(a) = energy(a)
        cycle
      end if
      work%s_half(1:nd, a) = momentum(1:nd, a) + 0.5_dp*dt*s%acc(1:nd, a)
      if (entropy) then
        work%eps_half(a) = work%entropy(a) + 0.5_dp*dt*s%dudt(a)
      else
        work%eps_half(a) = energy(a) + 0.5_dp*dt*s%dudt(a)
      end if
      work%n_half(a) = s%rho(a)*exp(-0.5_dp*dt*s%divv(a))
      work%v_half(1:nd, a) = s%v(1:nd, a)
      work%u_half(a) = s%u(a)
      work%p_half(a) = s%pressure(a)
    end do
    if (general) then
      call split_rates(opt, s)
      call metric_kick_drift(opt, s, momentum, dt, status, message)
    else
      call recover_range(opt, s, s%x, work%s_half, work%eps_half, work%n_half, work%v_half, &
                         work%u_half, work%p_half, status, message)
      if (status == SPH_OK) then
        do a = 1, s%n
          s%x(1:nd, a) = s%x(1:nd, a) + dt*work%v_half(1:nd, a)
        end do
      end if
    end if
    ! The density pass spans the processes: all of them must get there.
    if (present(exchanger)) call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    ! A particle that crossed a mirror wall is reflected, its momentum too.
    do axis = 1, nd
      if (opt%boundary(axis) /= BOUNDARY_MIRROR) cycle
      do a = 1, s%n
        if (s%frozen(a) /= 0) cycle
        if (s%x(axis, a) < opt%lower(axis) .or. s%x(axis, a) > opt%upper(axis)) then
          if (s%x(axis, a) < opt%lower(axis)) then
            s%x(axis, a) = 2.0_dp*opt%lower(axis) - s%x(axis, a)
          else
            s%x(axis, a) = 2.0_dp*opt%upper(axis) - s%x(axis, a)
          end if
          work%v_half(axis, a) = -work%v_half(axis, a)
          work%s_half(axis, a) = -work%s_half(axis, a)
          s%acc(axis, a) = -s%acc(axis, a)
          if (general) work%hydro_acc(axis, a) = -work%hydro_acc(axis, a)
        end if
      end do
    end do
    call wrap_periodic(opt, s%n, s%x)

    ! The rest of the step evaluates `evaluated`: the state itself, or with an
    ! accretion radius that the drift crossed, the state in which the
    ! particles inside are frozen and massless (absorb_after_drift).
    evaluated = s
    if (accreting) then
      call absorb_after_drift(opt, s, momentum, energy, nu, excluded, absorbed, info%absorbed)
      if (size(absorbed) > 0 .or. present(exchanger)) then
        evaluated%mass => nu
        evaluated%frozen => excluded
      end if
    end if

    ! Predicted S, epsilon at the end of the step (kept in `momentum` and
    ! `energy` until the second kick; the half-step values are in work).  In
    ! GR the kick is split: the hydrodynamic rate of the last evaluation and
    ! the metric's at (x_n+1, S_n+1/2) (see metric_kick_drift).
    do a = 1, s%n
      if (evaluated%frozen(a) /= 0) cycle
      if (general) then
        momentum(1:nd, a) = work%s_half(1:nd, a) &
                            + 0.5_dp*dt*(work%hydro_acc(1:nd, a) + work%metric_end(1:nd, a))
      else
        momentum(1:nd, a) = work%s_half(1:nd, a) + 0.5_dp*dt*s%acc(1:nd, a)
      end if
      energy(a) = work%eps_half(a) + 0.5_dp*dt*s%dudt(a)
      ! Starting guess of the h-N iteration (only its iteration count depends on it).
      s%h(a) = s%h(a)*exp(dt*s%divv(a)/nd)
    end do

    ! d(div v)/dt of the Cullen & Dehnen switch is differenced across the step.
    work%divv_old(1:s%n) = s%divv(1:s%n)
    if (accreting) then
      call density_pass(opt, evaluated, work%v_half, info, status, message, exchanger, absorbed)
      if (status /= SPH_OK) return
      call energy_at_entropy(opt, evaluated, momentum, energy, released(1), status, message, &
                             near_absorbed=.true.)
      if (present(exchanger)) call exchanger%agree(status, message)
      if (status /= SPH_OK) return
      if (present(exchanger)) call exchanger%sum_over_processes(released)
      info%energy_released = exact_value(released(1))
      call rates_at_density(opt, evaluated, momentum, energy, status, message, exchanger)
    else
      call evaluate_rates(opt, evaluated, momentum, energy, work%v_half, info, status, message, &
                          exchanger)
    end if
    if (status /= SPH_OK) return
    ! The second kick takes the new hydrodynamic rate (and F_g at x_n+1, S_n+1/2).
    if (general) call split_rates(opt, evaluated)

    do a = 1, s%n
      if (evaluated%frozen(a) /= 0) cycle
      if (general) then
        momentum(1:nd, a) = work%s_half(1:nd, a) &
                            + 0.5_dp*dt*(work%hydro_acc(1:nd, a) + work%metric_end(1:nd, a))
      else
        momentum(1:nd, a) = work%s_half(1:nd, a) + 0.5_dp*dt*s%acc(1:nd, a)
      end if
      energy(a) = work%eps_half(a) + 0.5_dp*dt*s%dudt(a)
    end do
    call recover_range(opt, evaluated, s%x, momentum, energy, s%rho, s%v, s%u, s%pressure, &
                       status, message)
    if (status /= SPH_OK) return
    call primitive_extras(opt, evaluated)
    if (.not. opt%test_particles) &
      call update_switches(opt, evaluated, dt, work%divv_old, work%shear2, work%sign_ratio, &
                           work%laplacian_u)
    call sr_timestep(opt, evaluated, momentum, energy, info%dt_courant, info%dt_force)
  end subroutine sr_advance

  !> The accretion radius (GR gas): the particles that the drift took inside
  !> it leave the run here, at x_n+1, before the evaluation there.  For the
  !> rest of the step they are frozen and massless (`excluded`, `nu`),
  !> so no pair term with them enters any sum: each of their former
  !> neighbours has had the first half kick of every pair with them, as they
  !> have, and gets no second one.  Their S_n+1/2 and epsilon_n+1/2 are left
  !> in `momentum` and `energy` (the caller removes them after the step and
  !> counts these as absorbed), so the totals close exactly, with one
  !> evaluation per step (removing them after the step needed a second
  !> evaluation of everyone's rates, to take their pair terms out of the
  !> next half kick).  Gas with epsilon as its energy variable only (see
  !> sr_advance).  `absorbed` lists them (halo copies too: their owners decide the same
  !> from the same drift), `count` this process's.
  subroutine absorb_after_drift(opt, s, momentum, energy, nu, excluded, absorbed, count)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    real(dp), intent(inout) :: momentum(:, :), energy(:)
    real(dp), allocatable, intent(out) :: nu(:)
    integer, allocatable, intent(out) :: excluded(:)
    integer, allocatable, intent(out) :: absorbed(:)
    integer, intent(out) :: count
    type(metric_t) :: m
    real(dp) :: x3(3)
    integer :: a, k, nd
    m = background_metric(opt)
    nd = opt%ndim
    excluded = s%frozen(1:s%n)
    nu = s%mass(1:s%n)
    do a = 1, s%n
      x3 = 0.0_dp
      x3(1:nd) = s%x(1:nd, a)
      if (s%frozen(a) == 0 .and. spheroidal_radius(m, x3) < opt%accretion_radius) &
        excluded(a) = -1
    end do
    absorbed = pack([(a, a=1, s%n)], excluded == -1)
    count = 0
    do k = 1, size(absorbed)
      a = absorbed(k)
      if (a <= s%n - s%halo) count = count + 1
      excluded(a) = 1
      nu(a) = 0.0_dp
      momentum(1:nd, a) = work%s_half(1:nd, a)
      energy(a) = work%eps_half(a)
    end do
  end subroutine absorb_after_drift


  !> The rates and time-step limits of the current state again, S kept:
  !> N and its grad-h factor summed anew (div v from the current v), the
  !> primitives recovered, the forces evaluated.  After particles leave the
  !> run (the GR accretion radius) the rates of their former neighbours held
  !> pair terms with them whose reciprocal half kick will never come; with
  !> the rates evaluated again the next kick conserves the totals exactly.
  !>
  !> epsilon is kept too, unless `keep_entropy` (GR gas only): then each
  !> particle keeps its entropy K = P / n^Gamma across the new summation of N,
  !> and epsilon follows (gr_recover_entropy).  That is for the accretion
  !> boundary: a removed neighbour lowers N at once, and with epsilon (so u)
  !> kept the gas left behind gains entropy without any work done on it; its
  !> pressure then stays above the adiabatic one and pushes back on the inflow
  !> (measured: the Bondi inflow 2.5 % slow near the boundary at 7200
  !> particles).  `energy_released` = sum nu (epsilon_before - epsilon_after),
  !> summed in particle order, is what the boundary took from the gas left, for
  !> the caller's count of absorbed totals.
  subroutine sr_rates(opt, s, momentum, energy, keep_entropy, energy_released, info, status, &
                      message, exchanger)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp), intent(inout) :: momentum(:, :), energy(:)
    logical, intent(in) :: keep_entropy
    real(dp), intent(out) :: energy_released
    type(step_info_t), intent(out) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    type(exact_sum_t) :: released(1)
    integer :: a
    logical :: entropy

    info = step_info_t()
    energy_released = 0.0_dp
    if (keep_entropy .and. (opt%physics /= PHYSICS_GENERAL_RELATIVISTIC .or. &
                            opt%test_particles)) then
      call set_error(status, message, SPH_ERR_INPUT, &
                     'keeping the entropy across the rates needs general-relativistic gas')
      return
    end if
    call check_state(opt, s, status, message)
    if (status == SPH_OK) call ensure_workspace(s%n, opt%ndim, status, message)
    if (present(exchanger)) call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    entropy = opt%energy_variable == ENERGY_VARIABLE_ENTROPY
    if (.not. opt%test_particles) then
      if (keep_entropy .or. entropy) call store_entropy(opt, s)
      call density_pass(opt, s, s%v, info, status, message, exchanger)
      if (status /= SPH_OK) return
      if (entropy) then
        ! The entropy variable keeps K anyway: recover_range turns it into epsilon.
        work%eps_half(1:s%n) = energy(1:s%n)
        do a = 1, s%n
          if (s%frozen(a) == 0) energy(a) = work%entropy(a)
        end do
      else if (keep_entropy) then
        call energy_at_entropy(opt, s, momentum, energy, released(1), status, message)
        if (present(exchanger)) call exchanger%agree(status, message)
        if (status /= SPH_OK) return
      end if
    end if
    call rates_at_density(opt, s, momentum, energy, status, message, exchanger)
    if (present(exchanger)) call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    if (entropy) then
      do a = 1, s%n - s%halo
        call exact_add(released(1), s%mass(a)*(work%eps_half(a) - energy(a)))
      end do
    end if
    ! An exact sum: the same bits for any number of threads or processes.
    if (present(exchanger) .and. (entropy .or. keep_entropy)) &
      call exchanger%sum_over_processes(released)
    energy_released = exact_value(released(1))
    call sr_timestep(opt, s, momentum, energy, info%dt_courant, info%dt_force)
  end subroutine sr_rates

  !> K = (Gamma - 1) u / n^(Gamma - 1) of every moving particle, n = N* / (sqrt(-g) Theta)
  !> at its x and v, in work%entropy (work%theta_guess keeps Theta).
  subroutine store_entropy(opt, s)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    type(metric_t) :: m
    real(dp) :: g(0:3, 0:3), g_inverse(0:3, 0:3), sqrt_minus_g, x3(3), v3(3), n
    integer :: a, nd
    nd = opt%ndim
    m = background_metric(opt)
    !$omp parallel do default(shared) private(g, g_inverse, sqrt_minus_g, x3, v3, n) &
    !$omp schedule(static)
    do a = 1, s%n
      x3 = 0.0_dp
      x3(1:nd) = s%x(1:nd, a)
      v3 = 0.0_dp
      v3(1:nd) = s%v(1:nd, a)
      call metric_at(m, x3, g, g_inverse, sqrt_minus_g)
      work%theta_guess(a) = generalised_lorentz(g, v3)
      n = s%rho(a)/(sqrt_minus_g*work%theta_guess(a))
      work%entropy(a) = (opt%gamma - 1.0_dp)*s%u(a)/n**(opt%gamma - 1.0_dp)
    end do
    !$omp end parallel do
  end subroutine store_entropy

  !> epsilon of every moving particle from its S, the stored K and the new N*
  !> (gr_recover_entropy); released += sum nu (epsilon_old - epsilon_new) over
  !> this process's particles.
  !>
  !> With `near_absorbed` only of the gas whose kernel reached a particle
  !> absorbed at this drift (work%near_absorbed; halo copies from their
  !> owners), K being K_n of the step's start (store_entropy): its N* drops at
  !> once with the lost neighbour, and with its predicted epsilon kept it would
  !> gain entropy without any work done on it (u rises), its pressure then
  !> pushing back on the inflow (measured before: the Bondi inflow 2.5 % slow
  !> behind the boundary at 7200 particles).  epsilon_n+1/2 moves with the
  !> change, so that the second kick starts from the new state.
  subroutine energy_at_entropy(opt, s, momentum, energy, released, status, message, &
                               near_absorbed)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp), intent(in) :: momentum(:, :)
    real(dp), intent(inout) :: energy(:)
    type(exact_sum_t), intent(inout) :: released
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    logical, intent(in), optional :: near_absorbed
    type(metric_t) :: m
    real(dp) :: g(0:3, 0:3), g_inverse(0:3, 0:3), sqrt_minus_g, x3(3), v3(3), s3(3)
    real(dp) :: u, pressure, eps
    integer :: a, nd
    logical :: near_only
    status = SPH_OK
    message = ''
    nd = opt%ndim
    near_only = .false.
    if (present(near_absorbed)) near_only = near_absorbed
    m = background_metric(opt)
    !$omp parallel do default(shared) &
    !$omp private(g, g_inverse, sqrt_minus_g, x3, v3, s3, u, pressure, eps) schedule(static)
    do a = 1, s%n
      work%failure(a) = RECOVER_OK
      work%eps_kept(a) = energy(a)
      if (s%frozen(a) /= 0) cycle
      if (near_only) then
        if (work%near_absorbed(a) == 0.0_dp) cycle
      end if
      x3 = 0.0_dp
      x3(1:nd) = s%x(1:nd, a)
      s3 = 0.0_dp
      s3(1:nd) = momentum(1:nd, a)
      v3 = 0.0_dp
      u = s%u(a)
      pressure = s%pressure(a)
      eps = energy(a)
      call metric_at(m, x3, g, g_inverse, sqrt_minus_g)
      call gr_recover_entropy(g_inverse, sqrt_minus_g, opt%gamma, s3, work%entropy(a), &
                              s%rho(a), v3, u, pressure, work%theta_guess(a), eps, &
                              work%failure(a))
      work%eps_kept(a) = eps
    end do
    !$omp end parallel do
    call first_failure(s%n - s%halo, status, message)
    if (status /= SPH_OK) return
    ! In particle order: the same sum for any number of threads.
    do a = 1, s%n
      if (a <= s%n - s%halo) call exact_add(released, s%mass(a)*(energy(a) - work%eps_kept(a)))
      if (near_only) work%eps_half(a) = work%eps_half(a) + (work%eps_kept(a) - energy(a))
      energy(a) = work%eps_kept(a)
    end do
  end subroutine energy_at_entropy

  !> The evaluation at the positions of the state: N and its grad-h factor
  !> (div v from `velocity`), the primitives from (S, epsilon, N), the rates.
  subroutine evaluate_rates(opt, s, momentum, energy, velocity, info, status, message, &
                            exchanger)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp), intent(inout) :: momentum(:, :), energy(:)
    real(dp), intent(in), target :: velocity(:, :)   ! may be s%v, which recovery rewrites after use
    type(step_info_t), intent(inout) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    status = SPH_OK
    message = ''
    if (.not. opt%test_particles) then
      call density_pass(opt, s, velocity, info, status, message, exchanger)
      if (status /= SPH_OK) return
    end if
    call rates_at_density(opt, s, momentum, energy, status, message, exchanger)
  end subroutine evaluate_rates

  !> The primitives from (S, epsilon, N) and the rates, N summed already.
  subroutine rates_at_density(opt, s, momentum, energy, status, message, exchanger)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp), intent(inout) :: momentum(:, :), energy(:)
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    call recover_range(opt, s, s%x, momentum, energy, s%rho, s%v, s%u, s%pressure, status, &
                       message)
    if (present(exchanger)) call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    call primitive_extras(opt, s)
    call force_pass(opt, s, status, message, exchanger)
  end subroutine rates_at_density

  !> Primitives of every particle from (S, epsilon, N) (for tests and the
  !> API): v, u, P, gamma; the pressures on entry are the first guesses.
  !> The message names the first particle that fails.
  subroutine sr_recover_all(ndim, gas_gamma, n, momentum, energy, density, v, u, pressure, &
                            lorentz, iterations, status, message)
    integer, intent(in) :: ndim, n
    real(dp), intent(in) :: gas_gamma, momentum(:, :), energy(:), density(:)
    real(dp), intent(inout) :: v(:, :), u(:), pressure(:), lorentz(:)
    integer, intent(out) :: iterations(:)
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: a, failure
    status = SPH_OK
    message = ''
    do a = 1, n
      call sr_recover(ndim, gas_gamma, momentum(:, a), energy(a), density(a), v(:, a), &
                      u(a), pressure(a), lorentz(a), failure, iterations(a))
      if (failure /= RECOVER_OK) then
        call recovery_error(a, failure, status, message)
        return
      end if
    end do
  end subroutine sr_recover_all

  !> Recover v, u, P of the moving particles (in parallel; gather-type:
  !> each particle writes only its own entries) and name the first failure.
  !> In GR the metric is taken at `positions`; test particles get epsilon = -U_0;
  !> with the entropy variable `energy` holds K on entry and epsilon on exit.
  subroutine recover_range(opt, s, positions, momentum, energy, density, v, u, pressure, &
                           status, message)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    real(dp), intent(in) :: positions(:, :), momentum(:, :), density(:)
    real(dp), intent(inout) :: energy(:), v(:, :), u(:), pressure(:)
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    type(metric_t) :: m
    real(dp) :: g(0:3, 0:3), g_inverse(0:3, 0:3), sqrt_minus_g, x3(3), s3(3), v3(3)
    real(dp) :: theta, eps
    integer :: a, used, nd
    logical :: general
    status = SPH_OK
    message = ''
    nd = opt%ndim
    general = opt%physics == PHYSICS_GENERAL_RELATIVISTIC
    m = background_metric(opt)
    !$omp parallel do default(shared) &
    !$omp private(used, g, g_inverse, sqrt_minus_g, x3, s3, v3, theta, eps) schedule(static)
    do a = 1, s%n
      work%failure(a) = RECOVER_OK
      if (s%frozen(a) /= 0) cycle
      if (.not. general) then
        call sr_recover(nd, opt%gamma, momentum(:, a), energy(a), density(a), v(:, a), &
                        u(a), pressure(a), work%lorentz(a), work%failure(a), used)
        cycle
      end if
      x3 = 0.0_dp
      x3(1:nd) = positions(1:nd, a)
      s3 = 0.0_dp
      s3(1:nd) = momentum(1:nd, a)
      v3 = 0.0_dp
      v3(1:nd) = v(1:nd, a)
      call metric_at(m, x3, g, g_inverse, sqrt_minus_g)
      if (opt%test_particles) then
        call geodesic_velocity(g_inverse, s3, v3, work%lorentz(a), energy(a), work%failure(a))
      else if (opt%energy_variable == ENERGY_VARIABLE_ENTROPY) then
        ! energy(a) is K on entry and epsilon on exit; Theta of the current v first.
        theta = generalised_lorentz(g, v3)
        if (.not. theta > 0.0_dp) theta = 1.0_dp
        eps = 0.0_dp
        call gr_recover_entropy(g_inverse, sqrt_minus_g, opt%gamma, s3, energy(a), density(a), &
                                v3, u(a), pressure(a), theta, eps, work%failure(a))
        if (work%failure(a) == RECOVER_OK) then
          energy(a) = eps
          work%lorentz(a) = theta
        end if
      else
        call gr_recover(g_inverse, sqrt_minus_g, opt%gamma, s3, energy(a), density(a), v3, &
                        u(a), pressure(a), work%lorentz(a), work%failure(a), used)
      end if
      ! The pair terms' dissipation is the SR one in the coordinate velocities,
      ! which needs |dx/dt| < 1 (coordinates moving or turning faster allow more).
      if (work%failure(a) == RECOVER_OK .and. .not. opt%test_particles .and. &
          .not. norm2(v3) < 1.0_dp) work%failure(a) = RECOVER_COORDINATE_SPEED
      if (work%failure(a) == RECOVER_OK) v(1:nd, a) = v3(1:nd)
    end do
    !$omp end parallel do
    ! A halo copy fails where its owner does, which reports it.
    call first_failure(s%n - s%halo, status, message)
  end subroutine recover_range

  !> The error of the first particle whose work%failure is set, if any.
  subroutine first_failure(n, status, message)
    integer, intent(in) :: n
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: a
    status = SPH_OK
    message = ''
    do a = 1, n
      if (work%failure(a) /= RECOVER_OK) then
        call recovery_error(a, work%failure(a), status, message)
        return
      end if
    end do
  end subroutine first_failure

  subroutine recovery_error(a, failure, status, message)
    integer, intent(in) :: a, failure
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    character(len=200) :: text
    select case (failure)
    case (RECOVER_NOT_FINITE)
      write (text, '(a,i0,a)') 'primitive recovery: particle ', a, &
        ' has a non-finite canonical momentum, energy or density'
      call set_error(status, message, SPH_ERR_STATE, trim(text))
    case (RECOVER_DENSITY)
      write (text, '(a,i0,a)') 'primitive recovery: particle ', a, &
        ' has a non-positive computing-frame density N'
      call set_error(status, message, SPH_ERR_STATE, trim(text))
    case (RECOVER_UNPHYSICAL)
      write (text, '(a,i0,a)') 'primitive recovery: particle ', a, &
        ' has epsilon^2 - S^2 < 1 (no state with u >= 0 and |v| < 1; time step too large?)'
      call set_error(status, message, SPH_ERR_STATE, trim(text))
    case (RECOVER_SPACELIKE)
      write (text, '(a,i0,a)') 'primitive recovery: particle ', a, &
        ' has a velocity that is not timelike in the metric'
      call set_error(status, message, SPH_ERR_STATE, trim(text))
    case (RECOVER_COORDINATE_SPEED)
      write (text, '(a,i0,a)') 'particle ', a, ' has a coordinate speed |dx/dt| >= 1, '// &
        'which the dissipation of the GR core (the SR one in coordinate velocities) '// &
        'does not support'
      call set_error(status, message, SPH_ERR_STATE, trim(text))
    case default
      write (text, '(a,i0)') 'primitive recovery: the pressure root find did not '// &
        'converge for particle ', a
      call set_error(status, message, SPH_ERR_CONVERGENCE, trim(text))
    end select
  end subroutine recovery_error

  !> N and its grad-h factor by the Newtonian h-rho iteration with the
  !> baryon numbers as masses (N_a = sum_b nu_b W_ab(h_a)); `v` gives div v.
  !> With an exchanger, the grid takes the frame of the whole set, the halo
  !> is skipped and then refreshed from its owners (N, Omega, h, div v);
  !> every process returns the status they agreed on.
  subroutine density_pass(opt, s, v, info, status, message, exchanger, absorbed)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp), intent(in) :: v(:, :)
    type(step_info_t), intent(inout) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    !> Particles that left the run at this drift (absorb_after_drift): then
    !> work%near_absorbed marks the gas whose kernel reaches one of them.
    integer, intent(in), optional :: absorbed(:)
    type(grid_frame_t) :: frame
    real(dp) :: support
    real(dp), allocatable :: fields(:, :)
    support = kernel_support(opt%kernel)
    call grid_frame(opt, s, frame, status, message, exchanger)
    if (status /= SPH_OK) return
    call build_grid(work%grid, opt, s%n, s%x, 0.5_dp*support*1.1_dp*frame%h_min, &
                    status, message, frame=frame)
    if (status == SPH_OK) &
      call compute_density(opt, work%grid, s%n, s%x, v, s%mass, s%mass, s%frozen, s%h, &
                           s%rho, s%omega, work%kappa, s%divv, work%shear2, work%matrix, &
                           work%velocity_gradient, work%failure, info%h_iterations, &
                           status, message, active=s%n - s%halo)
    if (present(absorbed) .and. status == SPH_OK) &
      call mark_near_absorbed(opt, s, support, absorbed, s%n - s%halo)
    if (.not. present(exchanger)) return
    call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    ! The relativistic pair terms need no per-particle matrices: kappa only
    ! (and the marks of the accretion radius, which need the owners' h).
    if (present(absorbed)) then
      allocate (fields(2, s%n))
      fields(2, :) = work%near_absorbed(1:s%n)
    else
      allocate (fields(1, s%n))
    end if
    fields(1, :) = work%kappa(1:s%n)
    call exchanger%exchange_values(opt, s, fields, status, message)
    work%kappa(1:s%n) = fields(1, :)
    if (present(absorbed)) work%near_absorbed(1:s%n) = fields(2, :)
  end subroutine density_pass

  !> work%near_absorbed(a) = 1 for each of the first `active` particles
  !> (not frozen) within its kernel's support (at its new h) of one of
  !> `absorbed`, else 0: a direct search, as the absorbed are few (minimum
  !> images on periodic axes).
  subroutine mark_near_absorbed(opt, s, support, absorbed, active)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    real(dp), intent(in) :: support
    integer, intent(in) :: absorbed(:), active
    integer :: a, k, nd
    real(dp) :: reach2, dx(3), length(3)
    logical :: periodic(3)
    nd = opt%ndim
    periodic = opt%boundary == BOUNDARY_PERIODIC
    length = opt%upper - opt%lower
    work%near_absorbed(1:s%n) = 0.0_dp
    if (size(absorbed) == 0) return
    !$omp parallel do default(shared) private(k, reach2, dx) schedule(static)
    do a = 1, active
      if (s%frozen(a) /= 0) cycle
      reach2 = (support*s%h(a))**2
      do k = 1, size(absorbed)
        dx(1:nd) = s%x(1:nd, a) - s%x(1:nd, absorbed(k))
        where (periodic(1:nd)) dx(1:nd) = dx(1:nd) - length(1:nd)*anint(dx(1:nd)/length(1:nd))
        if (sum(dx(1:nd)**2) < reach2) then
          work%near_absorbed(a) = 1.0_dp
          exit
        end if
      end do
    end do
    !$omp end parallel do
  end subroutine mark_near_absorbed

  !> gamma, w, P and c of every particle from v, u and N (for the frozen
  !> ones also P, which recovery does not touch).
  !> In GR gamma is the generalised Lorentz factor Theta of the metric at x
  !> and n = N* / (sqrt(-g) Theta); test particles are cold dust.
  subroutine primitive_extras(opt, s)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp) :: speed, rest_density, g(0:3, 0:3), g_inverse(0:3, 0:3), sqrt_minus_g, x3(3), v3(3)
    type(metric_t) :: m
    integer :: a, nd
    nd = opt%ndim
    if (opt%physics == PHYSICS_GENERAL_RELATIVISTIC) then
      m = background_metric(opt)
      do a = 1, s%n
        x3 = 0.0_dp
        x3(1:nd) = s%x(1:nd, a)
        v3 = 0.0_dp
        v3(1:nd) = s%v(1:nd, a)
        if (.not. s%mass(a) > 0.0_dp) then
          ! A particle absorbed at this drift (absorb_after_drift): no state
          ! at x_n+1 is recovered for it, and it weighs nothing in the sums.
          work%lorentz(a) = 1.0_dp
          s%pressure(a) = 0.0_dp
          work%enthalpy(a) = 1.0_dp
          s%sound_speed(a) = 0.0_dp
          cycle
        end if
        call metric_at(m, x3, g, g_inverse, sqrt_minus_g)
        work%lorentz(a) = generalised_lorentz(g, v3)
        if (opt%test_particles) then
          s%pressure(a) = 0.0_dp
          work%enthalpy(a) = 1.0_dp
          s%sound_speed(a) = 0.0_dp
          cycle
        end if
        rest_density = s%rho(a)/(sqrt_minus_g*work%lorentz(a))
        s%pressure(a) = (opt%gamma - 1.0_dp)*rest_density*s%u(a)
        work%enthalpy(a) = 1.0_dp + s%u(a) + (opt%gamma - 1.0_dp)*s%u(a)
        s%sound_speed(a) = sr_sound_speed(opt%gamma, s%pressure(a), rest_density, s%u(a))
      end do
      return
    end if
    do a = 1, s%n
      speed = norm2(s%v(1:nd, a))
      work%lorentz(a) = 1.0_dp/sqrt((1.0_dp - speed)*(1.0_dp + speed))
      rest_density = s%rho(a)/work%lorentz(a)
      s%pressure(a) = (opt%gamma - 1.0_dp)*rest_density*s%u(a)
      work%enthalpy(a) = 1.0_dp + s%u(a) + (opt%gamma - 1.0_dp)*s%u(a)
      s%sound_speed(a) = sr_sound_speed(opt%gamma, s%pressure(a), rest_density, s%u(a))
    end do
  end subroutine primitive_extras

  !> The pair grid with the converged h, then the relativistic forces.
  subroutine force_pass(opt, s, status, message, exchanger)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    type(grid_frame_t) :: frame
    real(dp) :: support
    status = SPH_OK
    message = ''
    if (opt%test_particles) then
      s%acc(:, 1:s%n) = 0.0_dp
      s%dudt(1:s%n) = 0.0_dp
      work%signal_speed(1:s%n) = 0.0_dp
    else
      support = kernel_support(opt%kernel)
      call grid_frame(opt, s, frame, status, message, exchanger)
      if (status /= SPH_OK) return
      call build_grid(work%grid, opt, s%n, s%x, 0.5_dp*support*frame%h_min, &
                      status, message, s%h, support, frame=frame)
      if (status /= SPH_OK) return
      call check_search_radius(work%grid, support*frame%h_max, status, message)
      if (status /= SPH_OK) return
      call compute_sr_forces(opt, work%grid, s%n, s%x, s%v, s%mass, s%u, s%h, s%rho, s%omega, &
                             s%pressure, s%sound_speed, work%lorentz, work%enthalpy, s%alpha, &
                             s%alpha_u, s%divv, s%frozen, s%acc, s%dudt, work%signal_speed, &
                             work%laplacian_u, work%sign_ratio, work%density_rate, &
                             active=s%n - s%halo)
      if (opt%energy_variable == ENERGY_VARIABLE_ENTROPY) call entropy_rates(opt, s)
    end if
    if (opt%physics == PHYSICS_GENERAL_RELATIVISTIC) call add_metric_source(opt, s)
  end subroutine force_pass

  !> The entropy variable's rate from the pair sums (before the metric's source
  !> is added to dS/dt).  With the first law du = P dn / n^2 + dq, the
  !> definitions 227, 228, 230 and N* = Theta n (sqrt(-g) = 1 for every metric
  !> of sph_metric) give along a particle's path
  !>   d epsilon = v^i dS_i + P dN* / N*^2 + dq / Theta
  !> once the metric's source in dS_i cancels the change of Theta along the
  !> path, so the heat is dq/dt = Theta (deps/dt - v^i dS_i/dt - P (dN*/dt) / N*^2)
  !> with the pair sums of sph_sr_hydro and their dN*/dt, and
  !> dK/dt = (Gamma - 1) n^(1 - Gamma) dq/dt.  Without dissipation the pair sums
  !> make dq/dt zero to round-off (the variational scheme is adiabatic).
  subroutine entropy_rates(opt, s)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp) :: heat, rest_density
    integer :: a, nd
    nd = opt%ndim
    !$omp parallel do default(shared) private(heat, rest_density) schedule(static)
    do a = 1, s%n
      if (s%frozen(a) /= 0) cycle
      heat = work%lorentz(a)*(s%dudt(a) - dot_product(s%v(1:nd, a), s%acc(1:nd, a)) &
                              - s%pressure(a)*work%density_rate(a)/s%rho(a)**2)
      rest_density = s%rho(a)/work%lorentz(a)
      s%dudt(a) = (opt%gamma - 1.0_dp)*heat/rest_density**(opt%gamma - 1.0_dp)
    end do
    !$omp end parallel do
  end subroutine entropy_rates

  !> The metric's source term of the momentum equation (seed lecture eq. 226;
  !> Liptai & Price 2019, eq. 31):  dS_i/dt += sqrt(-g)/(2 N*) T^mu_nu d_i g_mu_nu
  !> with T^mu_nu = n w U^mu U^nu + P g^mu_nu and U^mu = Theta v^mu, that is
  !>   (w Theta / 2) v^mu v^nu d_i g_mu_nu + (sqrt(-g) P / (2 N*)) g^mu_nu d_i g_mu_nu
  !> (N* = sqrt(-g) Theta n); for dust on a geodesic it is d U_i/dt.
  subroutine add_metric_source(opt, s)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    type(metric_t) :: m
    real(dp) :: g(0:3, 0:3), g_inverse(0:3, 0:3), dg(0:3, 0:3, 3), sqrt_minus_g, x3(3)
    real(dp) :: vmu(0:3), enthalpy
    integer :: a, nd
    m = background_metric(opt)
    if (.not. is_curved(m)) return
    nd = opt%ndim
    !$omp parallel do default(shared) private(g, g_inverse, dg, sqrt_minus_g, x3, vmu, enthalpy) &
    !$omp schedule(static)
    do a = 1, s%n
      if (s%frozen(a) /= 0) cycle
      x3 = 0.0_dp
      x3(1:nd) = s%x(1:nd, a)
      vmu = 0.0_dp
      vmu(0) = 1.0_dp
      vmu(1:nd) = s%v(1:nd, a)
      call metric_at(m, x3, g, g_inverse, sqrt_minus_g)
      call metric_derivatives(m, x3, dg)
      enthalpy = 1.0_dp + opt%gamma*s%u(a)
      if (opt%test_particles) enthalpy = 1.0_dp
      s%acc(1:nd, a) = s%acc(1:nd, a) &
        + metric_force(g_inverse, sqrt_minus_g, dg, vmu(1:3), generalised_lorentz(g, vmu(1:3)), &
                       enthalpy, s%pressure(a), s%rho(a), nd)
    end do
    !$omp end parallel do
  end subroutine add_metric_source

  !> work%hydro_acc = dS/dt - F_g(x_n, state_n): the hydrodynamic part of the
  !> last evaluation's rate, from the caller's arrays alone (nothing is kept
  !> in the workspace between steps; F_g is recomputed from the same inputs
  !> as add_metric_source used, so for test particles the part is exactly 0).
  subroutine split_rates(opt, s)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    type(metric_t) :: m
    real(dp) :: g(0:3, 0:3), g_inverse(0:3, 0:3), dg(0:3, 0:3, 3), sqrt_minus_g, x3(3), v3(3)
    real(dp) :: enthalpy
    integer :: a, nd
    m = background_metric(opt)
    nd = opt%ndim
    !$omp parallel do default(shared) private(g, g_inverse, dg, sqrt_minus_g, x3, v3, enthalpy) &
    !$omp schedule(static)
    do a = 1, s%n
      work%hydro_acc(1:nd, a) = s%acc(1:nd, a)
      if (s%frozen(a) /= 0 .or. .not. is_curved(m)) cycle
      x3 = 0.0_dp
      x3(1:nd) = s%x(1:nd, a)
      v3 = 0.0_dp
      v3(1:nd) = s%v(1:nd, a)
      call metric_at(m, x3, g, g_inverse, sqrt_minus_g)
      call metric_derivatives(m, x3, dg)
      enthalpy = 1.0_dp + opt%gamma*s%u(a)
      if (opt%test_particles) enthalpy = 1.0_dp
      work%hydro_acc(1:nd, a) = s%acc(1:nd, a) &
        - metric_force(g_inverse, sqrt_minus_g, dg, v3, generalised_lorentz(g, v3), enthalpy, &
                       s%pressure(a), s%rho(a), nd)
    end do
    !$omp end parallel do
  end subroutine split_rates

  !> The source term of eq. 226 for a particle with coordinate velocity v,
  !> Theta, enthalpy w, pressure P and density N* (see add_metric_source).
  pure function metric_force(g_inverse, sqrt_minus_g, dg, v, theta, enthalpy, pressure, &
                             density, nd) result(force)
    real(dp), intent(in) :: g_inverse(0:3, 0:3), sqrt_minus_g, dg(0:3, 0:3, 3), v(3)
    real(dp), intent(in) :: theta, enthalpy, pressure, density
    integer, intent(in) :: nd
    real(dp) :: force(nd), vmu(0:3)
    integer :: i
    vmu(0) = 1.0_dp
    vmu(1:3) = v
    do i = 1, nd
      force(i) = 0.5_dp*enthalpy*theta*dot_product(vmu, matmul(dg(:, :, i), vmu))
      if (pressure /= 0.0_dp) force(i) = force(i) &
        + 0.5_dp*sqrt_minus_g*pressure/density*sum(g_inverse*dg(:, :, i))
    end do
  end function metric_force

  !> The first kick and the drift of the GR step, as the generalised leapfrog
  !> for a Hamiltonian H(x, S) that is not separable (Leimkuhler & Reich 2004,
  !> sec. 4.1; the scheme of Liptai & Price 2019, sec. 2.6), with the
  !> hydrodynamic rate F_h of the last evaluation held fixed:
  !>   S_n+1/2 = S_n + dt/2 [F_h + F_g(x_n, S_n+1/2)]
  !>   x_n+1   = x_n + dt/2 [v(x_n, S_n+1/2) + v(x_n+1, S_n+1/2)]
  !> (each a fixed-point iteration per particle; F_g the metric's source and
  !> v the recovered velocity), and the second kick (in sr_advance) adds
  !> dt/2 [F_h,n+1 + F_g(x_n+1, S_n+1/2)], F_g kept here in work%metric_end.
  !> For test particles (F_h = 0) this is the symplectic, time-symmetric
  !> scheme, so energy and angular momentum errors stay bounded over many
  !> orbits; in flat space v does not depend on x and it is the SR step.
  !> On entry work%s_half holds S_n + dt/2 (F_h + F_g(x_n, S_n)) (sr_advance's
  !> first guess), eps_half and n_half the half-step epsilon and N*.
  subroutine metric_kick_drift(opt, s, momentum, dt, status, message)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp), intent(in) :: momentum(:, :), dt
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    type(metric_t) :: m
    integer :: a, nd, k, failure
    integer, parameter :: max_iterations = 50
    real(dp), parameter :: tolerance = 4.0_dp*epsilon(1.0_dp)
    real(dp) :: x0(3), x1(3), s_half(3), s_new(3), v0(3), v1(3), x_new(3), force(3)
    real(dp) :: u, pressure, theta, scale
    type(metric_point_t) :: point
    character(len=120) :: text

    status = SPH_OK
    message = ''
    m = background_metric(opt)
    nd = opt%ndim
    !$omp parallel do default(shared) schedule(static) &
    !$omp private(x0, x1, s_half, s_new, v0, v1, x_new, force, u, pressure, theta, scale, k, &
    !$omp         failure, point)
    do a = 1, s%n
      work%failure(a) = RECOVER_OK
      if (s%frozen(a) /= 0) then
        ! Frozen particles keep v and move with it, as in the SR step.
        work%metric_end(1:nd, a) = 0.0_dp
        s%x(1:nd, a) = s%x(1:nd, a) + dt*s%v(1:nd, a)
        cycle
      end if
      x0 = 0.0_dp
      x0(1:nd) = s%x(1:nd, a)
      s_half = 0.0_dp
      s_half(1:nd) = work%s_half(1:nd, a)
      u = work%u_half(a)
      pressure = work%p_half(a)
      theta = 1.0_dp
      ! The implicit half kick (at the fixed x_n).
      call evaluate_point(m, x0, point)
      do k = 1, max_iterations
        call local_state(opt, point, s_half, work%eps_half(a), work%n_half(a), v0, u, &
                         pressure, theta, force, failure)
        if (failure /= RECOVER_OK) exit
        s_new = 0.0_dp
        s_new(1:nd) = momentum(1:nd, a) + 0.5_dp*dt*(work%hydro_acc(1:nd, a) + force(1:nd))
        scale = tolerance*max(norm2(s_new), 1.0_dp)
        if (norm2(s_new - s_half) <= scale) then
          s_half = s_new
          exit
        end if
        s_half = s_new
        if (k == max_iterations) failure = RECOVER_NO_CONVERGENCE_KICK
      end do
      if (failure == RECOVER_OK) call local_state(opt, point, s_half, work%eps_half(a), &
                                                  work%n_half(a), v0, u, pressure, theta, &
                                                  force, failure)
      ! The implicit drift, from the explicit guess x_n + dt v(x_n, S_n+1/2).
      x1 = x0 + dt*v0
      do k = 1, max_iterations
        if (failure /= RECOVER_OK) exit
        call evaluate_point(m, x1, point)
        call local_state(opt, point, s_half, work%eps_half(a), work%n_half(a), v1, u, &
                         pressure, theta, force, failure)
        if (failure /= RECOVER_OK) exit
        x_new = x0 + 0.5_dp*dt*(v0 + v1)
        if (norm2(x_new - x1) <= tolerance*max(norm2(x_new), dt*norm2(v1), tiny(1.0_dp))) then
          x1 = x_new
          exit
        end if
        x1 = x_new
        if (k == max_iterations) failure = RECOVER_NO_CONVERGENCE_KICK
      end do
      if (failure == RECOVER_OK) call evaluate_point(m, x1, point)
      if (failure == RECOVER_OK) call local_state(opt, point, s_half, work%eps_half(a), &
                                                  work%n_half(a), v1, u, pressure, theta, &
                                                  force, failure)
      work%failure(a) = failure
      if (failure /= RECOVER_OK) cycle
      work%s_half(1:nd, a) = s_half(1:nd)
      work%v_half(1:nd, a) = 0.5_dp*(v0(1:nd) + v1(1:nd))
      work%u_half(a) = u
      work%p_half(a) = pressure
      work%metric_end(1:nd, a) = force(1:nd)
      s%x(1:nd, a) = x1(1:nd)
    end do
    !$omp end parallel do
    do a = 1, s%n
      if (work%failure(a) == RECOVER_NO_CONVERGENCE_KICK) then
        write (text, '(a,i0,a)') 'particle ', a, ': the implicit kick or drift of the GR '// &
          'step did not converge (time step too large?)'
        call set_error(status, message, SPH_ERR_CONVERGENCE, trim(text))
        return
      else if (work%failure(a) /= RECOVER_OK) then
        call recovery_error(a, work%failure(a), status, message)
        return
      end if
    end do
  end subroutine metric_kick_drift

  !> The metric at a point, as local_state needs it (evaluated once per
  !> position of the fixed-point iterations).
  pure subroutine evaluate_point(m, x, point)
    type(metric_t), intent(in) :: m
    real(dp), intent(in) :: x(3)
    type(metric_point_t), intent(out) :: point
    real(dp) :: g(0:3, 0:3)
    call metric_at(m, x, g, point%g_inverse, point%sqrt_minus_g)
    point%curved = is_curved(m)
    point%dg = 0.0_dp
    if (point%curved) call metric_derivatives(m, x, point%dg)
  end subroutine evaluate_point

  !> Velocity, u, P, Theta and the metric's source term F_g of a particle
  !> with (S, epsilon, N*) at a point (u and P carry the first guess in); with
  !> the entropy variable `energy` is K and theta carries the first guess in.
  pure subroutine local_state(opt, point, momentum, energy, density, v, u, pressure, theta, &
                              force, failure)
    type(sph_options_t), intent(in) :: opt
    type(metric_point_t), intent(in) :: point
    real(dp), intent(in) :: momentum(3), energy, density
    real(dp), intent(out) :: v(3), force(3)
    real(dp), intent(inout) :: u, pressure, theta
    integer, intent(out) :: failure
    real(dp) :: eps, enthalpy
    integer :: used
    force = 0.0_dp
    v = 0.0_dp
    if (opt%energy_variable == ENERGY_VARIABLE_ENTROPY) then
      call gr_recover_entropy(point%g_inverse, point%sqrt_minus_g, opt%gamma, momentum, energy, &
                              density, v, u, pressure, theta, eps, failure)
      enthalpy = 1.0_dp + opt%gamma*u
    else if (opt%test_particles) then
      theta = 1.0_dp
      call geodesic_velocity(point%g_inverse, momentum, v, theta, eps, failure)
      enthalpy = 1.0_dp
      u = 0.0_dp
      pressure = 0.0_dp
    else
      call gr_recover(point%g_inverse, point%sqrt_minus_g, opt%gamma, momentum, energy, density, &
                      v, u, pressure, theta, failure, used)
      enthalpy = 1.0_dp + opt%gamma*u
    end if
    if (failure /= RECOVER_OK .or. .not. point%curved) return
    force(1:opt%ndim) = metric_force(point%g_inverse, point%sqrt_minus_g, point%dg, v, theta, &
                                     enthalpy, pressure, density, opt%ndim)
  end subroutine local_state

  !> The background of the options (Minkowski unless general-relativistic).
  pure function background_metric(opt) result(m)
    type(sph_options_t), intent(in) :: opt
    type(metric_t) :: m
    m = metric_t()
    if (opt%physics /= PHYSICS_GENERAL_RELATIVISTIC) return
    m%kind = opt%metric
    m%mass = opt%black_hole_mass
    m%spin = opt%black_hole_spin
    m%frame_velocity = opt%frame_velocity
  end function background_metric

  !> S_i, epsilon, Theta of a particle from v, u, N* with the metric at x.
  subroutine metric_conserved(opt, nd, x, v, u, density, momentum, energy, theta, failure)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: nd
    real(dp), intent(in) :: x(:), v(:), u, density
    real(dp), intent(inout) :: momentum(:), energy, theta
    integer, intent(out) :: failure
    real(dp) :: g(0:3, 0:3), g_inverse(0:3, 0:3), sqrt_minus_g, x3(3), v3(3), s3(3)
    x3 = 0.0_dp
    x3(1:nd) = x(1:nd)
    v3 = 0.0_dp
    v3(1:nd) = v(1:nd)
    call metric_at(background_metric(opt), x3, g, g_inverse, sqrt_minus_g)
    ! Test particles: u = 0 and any positive N* give w = 1.
    call gr_conserved(g, sqrt_minus_g, opt%gamma, v3, u, max(density, tiny(1.0_dp)), s3, &
                      energy, theta, failure)
    if (failure == RECOVER_OK) momentum(1:nd) = s3(1:nd)
  end subroutine metric_conserved

  !> Courant condition dt = C h / v_sig with the relativistic signal speed
  !> of sph_sr_hydro.  In place of the Newtonian sqrt(h / |a|) (|v| < 1
  !> bounds the drift anyway) the force criterion keeps every state
  !> recoverable: the predictor kick of length dt must leave
  !> theta = epsilon^2 - S^2 - 1 (~2u; no state with u >= 0 below zero)
  !> above (1 - C_f) of its value, as the Newtonian cooling criterion keeps
  !> u positive.  theta(t + D) = theta + 2 D (eps eps' - S.S') + D^2 (eps'^2 - S'^2).
  subroutine sr_timestep(opt, s, momentum, energy, dt_courant, dt_force)
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    real(dp), intent(in) :: momentum(:, :), energy(:)
    real(dp), intent(out) :: dt_courant, dt_force
    real(dp) :: s_norm, theta, a2, b1, c0, disc, q, root, r, k_now
    real(dp) :: g(0:3, 0:3), g_inverse(0:3, 0:3), sqrt_minus_g, x3(3), p(0:3), dp_dt(0:3)
    type(metric_t) :: m
    integer :: a, nd
    logical :: general
    nd = opt%ndim
    general = opt%physics == PHYSICS_GENERAL_RELATIVISTIC
    m = background_metric(opt)
    dt_courant = huge(1.0_dp)
    dt_force = huge(1.0_dp)
    do a = 1, s%n - s%halo
      if (s%frozen(a) /= 0) cycle
      if (work%signal_speed(a) > 0.0_dp) &
        dt_courant = min(dt_courant, opt%courant*s%h(a)/work%signal_speed(a))
      if (is_curved(m) .and. opt%test_particles) then
        ! Test particles resolve their orbit about the hole, as the point-mass
        ! criterion does for sinks; gas is held by the Courant and force limits
        ! below, whose rates include the metric source (a limit on the orbit too
        ! took 3.6x the steps on the Bondi flow for the same errors).
        x3 = 0.0_dp
        x3(1:nd) = s%x(1:nd, a)
        r = spheroidal_radius(m, x3)
        dt_force = min(dt_force, opt%orbit_factor*sqrt(r**3/m%mass))
      end if
      if (opt%test_particles) cycle
      if (opt%energy_variable == ENERGY_VARIABLE_ENTROPY) then
        ! Every K >= 0 is a state: only a falling K (conduction) limits the step.
        if (s%dudt(a) < 0.0_dp) then
          k_now = (opt%gamma - 1.0_dp)*s%u(a) &
                  /(s%rho(a)/work%lorentz(a))**(opt%gamma - 1.0_dp)
          dt_force = min(dt_force, opt%force_factor*k_now/(-s%dudt(a)))
        end if
        cycle
      end if
      if (general) then
        ! theta = -g^mu_nu p_mu p_nu - 1 for the covector p = (-epsilon, S) at
        ! P = 0 (w(0)^2 - 1, see sph_gr_primitives), quadratic along the kick.
        x3 = 0.0_dp
        x3(1:nd) = s%x(1:nd, a)
        call metric_at(m, x3, g, g_inverse, sqrt_minus_g)
        p = 0.0_dp
        p(0) = -energy(a)
        p(1:nd) = momentum(1:nd, a)
        dp_dt = 0.0_dp
        dp_dt(0) = -s%dudt(a)
        dp_dt(1:nd) = s%acc(1:nd, a)
        theta = -dot_product(p, matmul(g_inverse, p)) - 1.0_dp
        if (.not. theta > 0.0_dp) cycle
        a2 = -dot_product(dp_dt, matmul(g_inverse, dp_dt))
        b1 = -2.0_dp*dot_product(p, matmul(g_inverse, dp_dt))
      else
        s_norm = norm2(momentum(1:nd, a))
        theta = (energy(a) - s_norm)*(energy(a) + s_norm) - 1.0_dp
        if (.not. theta > 0.0_dp) cycle
        a2 = s%dudt(a)**2 - dot_product(s%acc(1:nd, a), s%acc(1:nd, a))
        b1 = 2.0_dp*(energy(a)*s%dudt(a) - dot_product(momentum(1:nd, a), s%acc(1:nd, a)))
      end if
      c0 = opt%force_factor*theta
      ! Smallest positive root D of a2 D^2 + b1 D + c0 = 0 (c0 > 0), if any.
      disc = b1*b1 - 4.0_dp*a2*c0
      if (disc < 0.0_dp) cycle
      q = -0.5_dp*(b1 + sign(sqrt(disc), b1))
      root = huge(1.0_dp)
      if (q /= 0.0_dp) then
        if (c0/q > 0.0_dp) root = min(root, c0/q)
      end if
      if (a2 /= 0.0_dp) then
        if (q/a2 > 0.0_dp) root = min(root, q/a2)
      end if
      if (root < huge(1.0_dp)) dt_force = min(dt_force, root)
    end do
  end subroutine sr_timestep

  subroutine ensure_workspace(n, ndim, status, message)
    integer, intent(in) :: n, ndim
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: alloc_stat
    status = SPH_OK
    message = ''
    if (allocated(work%eps_half)) then
      if (size(work%eps_half) == n .and. size(work%s_half, 1) == ndim) return
      deallocate (work%s_half, work%v_half, work%hydro_acc, work%metric_end, work%eps_half, work%u_half, work%p_half, &
                  work%n_half, work%lorentz, work%enthalpy, work%signal_speed, work%shear2, &
                  work%kappa, work%matrix, work%velocity_gradient, work%failure, &
                  work%divv_old, work%laplacian_u, work%sign_ratio, work%entropy, &
                  work%theta_guess, work%density_rate, work%near_absorbed, work%eps_kept)
    end if
    allocate (work%s_half(ndim, n), work%v_half(ndim, n), work%hydro_acc(ndim, n), &
              work%metric_end(ndim, n), work%eps_half(n), work%u_half(n), &
              work%p_half(n), work%n_half(n), work%lorentz(n), work%enthalpy(n), &
              work%signal_speed(n), work%shear2(n), work%kappa(n), &
              work%matrix(ndim*ndim, n), work%velocity_gradient(ndim*ndim, n), &
              work%failure(n), work%divv_old(n), work%laplacian_u(n), work%sign_ratio(n), &
              work%entropy(n), work%theta_guess(n), work%density_rate(n), &
              work%near_absorbed(n), work%eps_kept(n), stat=alloc_stat)
    if (alloc_stat /= 0) then
      call set_error(status, message, SPH_ERR_MEMORY, 'cannot allocate the SR step workspace')
      return
    end if
    work%lorentz = 1.0_dp
    work%enthalpy = 1.0_dp
    work%n_half = 1.0_dp
    work%divv_old = 0.0_dp
    work%laplacian_u = 0.0_dp
    work%sign_ratio = 0.0_dp
  end subroutine ensure_workspace
end module sph_sr_step
