!> The only file f2py sees: plain c_double / c_int scalars and arrays.
!>
!> Python keeps particle arrays as C-ordered (n, ndim) float64 arrays and
!> passes their transposes, which are Fortran-ordered (ndim, n) views, so
!> no array is copied.  `intent(inout)` arrays make f2py refuse anything
!> else (a C-ordered or float32 array raises instead of being copied).
!> Every routine returns `status` (0 = success) and a message.
module api
  use, intrinsic :: iso_c_binding, only: c_double, c_int
  use sph_kinds, only: dp
  use sph_errors, only: SPH_OK, SPH_ERR_INPUT, set_error
  use sph_config, only: sph_options_t
  use sph_kernels, only: kernel_is_valid, kernel_support, kernel_w, kernel_dwdr, kernel_dwdh
  use sph_neighbours, only: cell_grid_t, neighbour_list_t, build_grid, find_neighbours, &
                            reserve_list, check_search_radius
  use sph_step, only: step_info_t
  use sph_driver, only: driver_configure, driver_options, driver_derivatives, driver_step, &
                        driver_sr_derivatives, driver_sr_step, driver_sr_rates, driver_part, &
                        driver_accrete
  use sph_sr_step, only: sr_recover_all
  use sph_metric, only: metric_t, METRIC_MINKOWSKI, METRIC_MOVING_FRAME, is_curved, metric_at, &
                        metric_derivatives, spheroidal_radius
  use sph_gr_primitives, only: gr_conserved, gr_recover, gr_recover_entropy
  use sph_sr_primitives, only: RECOVER_OK
  use sph_gradients, only: field_gradient
  use sph_ordering, only: sort_morton => morton_order
  use sph_threads, only: team_size
  use sph_softening, only: softened_shapes
  use sph_gravity_tree, only: gravity_tree_t, gravity_settings_t, gravity_stats_t, &
                              compute_gravity
  use sph_exact_sum, only: exact_sum_t, exact_add, exact_merge, exact_value
  !$ use omp_lib, only: omp_set_num_threads, omp_get_max_threads
  implicit none
  private

  public :: configure, derivatives, step, kernel_values, support_radius
  public :: neighbour_lists, gradient_estimate, copy_array, set_threads, max_threads, &
            step_threads
  public :: sr_derivatives, sr_step, sr_rates, sr_primitives, gr_metric, gr_primitives, &
            gr_primitives_at_entropy, gr_conserved_values
  public :: evaluate_part, last_step_seconds, morton_order
  public :: softened_kernel, gravity_field, accrete, exact_total

  !> Wall time spent inside the last call of `step` (to measure the Python
  !> layer's share of a step).
  real(dp), save :: seconds_in_last_step = 0.0_dp

contains

  !> Validate and activate the run options (see sph_config for meanings).
  subroutine configure(ndim, kernel, eta, h_tolerance, h_max_iterations, gamma, &
                       formulation, alpha_min, alpha_max, beta, av_switch, av_decay, &
                       alpha_u, cond_switch, courant, force_factor, dt_min, boundary, &
                       lower, upper, gravity, gradient, volume, volume_exponent, &
                       reconstruction, physics, sr_dissipation, cond_signal, self_gravity, &
                       gravitational_constant, opening_angle, softening, softening_length, &
                       free_fall_factor, orbit_factor, external_potential, potential_mass, &
                       potential_centre, schwarzschild_radius, pairs_per_thread, metric, &
                       black_hole_mass, black_hole_spin, test_particles, frame_velocity, &
                       energy_variable, accretion_radius, status, message)
    integer(c_int), intent(in) :: ndim, kernel, h_max_iterations, formulation, physics
    integer(c_int), intent(in) :: self_gravity, softening, external_potential
    real(c_double), intent(in) :: gravitational_constant, opening_angle, softening_length
    real(c_double), intent(in) :: free_fall_factor, orbit_factor, potential_mass
    real(c_double), intent(in) :: potential_centre(3), schwarzschild_radius, pairs_per_thread
    integer(c_int), intent(in) :: metric, test_particles, energy_variable
    real(c_double), intent(in) :: black_hole_mass, black_hole_spin, frame_velocity(3)
    real(c_double), intent(in) :: accretion_radius
    integer(c_int), intent(in) :: sr_dissipation, cond_signal
    integer(c_int), intent(in) :: av_switch, cond_switch, gradient, volume, reconstruction
    real(c_double), intent(in) :: volume_exponent
    real(c_double), intent(in) :: eta, h_tolerance, gamma, alpha_min, alpha_max, beta
    real(c_double), intent(in) :: av_decay, alpha_u, courant, force_factor, dt_min
    integer(c_int), intent(in) :: boundary(3)
    real(c_double), intent(in) :: lower(3), upper(3), gravity(3)
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    type(sph_options_t) :: opt
    integer :: stat

    opt%ndim = ndim
    opt%kernel = kernel
    opt%eta = eta
    opt%h_tolerance = h_tolerance
    opt%h_max_iterations = h_max_iterations
    opt%gamma = gamma
    opt%formulation = formulation
    opt%alpha_min = alpha_min
    opt%alpha_max = alpha_max
    opt%beta = beta
    opt%av_switch = av_switch
    opt%av_decay = av_decay
    opt%alpha_u = alpha_u
    opt%cond_switch = cond_switch
    opt%courant = courant
    opt%force_factor = force_factor
    opt%dt_min = dt_min
    opt%boundary = boundary
    opt%lower = lower
    opt%upper = upper
    opt%gravity = gravity
    opt%gradient = gradient
    opt%volume = volume
    opt%volume_exponent = volume_exponent
    opt%reconstruction = reconstruction
    opt%physics = physics
    opt%sr_dissipation = sr_dissipation
    opt%energy_variable = energy_variable
    opt%cond_signal = cond_signal
    opt%self_gravity = self_gravity
    opt%gravitational_constant = gravitational_constant
    opt%opening_angle = opening_angle
    opt%softening = softening
    opt%softening_length = softening_length
    opt%free_fall_factor = free_fall_factor
    opt%orbit_factor = orbit_factor
    opt%external_potential = external_potential
    opt%potential_mass = potential_mass
    opt%potential_centre = potential_centre
    opt%schwarzschild_radius = schwarzschild_radius
    opt%pairs_per_thread = pairs_per_thread
    opt%metric = metric
    opt%black_hole_mass = black_hole_mass
    opt%black_hole_spin = black_hole_spin
    opt%test_particles = test_particles /= 0
    opt%frame_velocity = frame_velocity
    opt%accretion_radius = accretion_radius
    call driver_configure(opt, stat, message)
    status = stat
  end subroutine configure

  !> Density, pressure, forces and the next time-step limits of the first
  !> gas_count particles and sink_count sinks (point masses) of arrays of n
  !> and ns >= 1 slots (f2py refuses zero-size arrays of two variable
  !> dimensions, so a run without gas or without sinks passes one unused
  !> slot).  `limits` = (dt_courant, dt_force, dt_gravity), `energy` the
  !> gravitational potential energy.
  subroutine derivatives(gas_count, sink_count, ndim, n, x, v, acc, mass, u, dudt, h, rho, &
                         omega, pressure, sound_speed, alpha, alpha_u, divv, potential, frozen, &
                         ns, sink_x, sink_v, sink_acc, sink_spin, sink_torque, sink_mass, &
                         sink_radius, sink_softening, sink_potential, limits, energy, &
                         h_iterations, status, message)
    integer(c_int), intent(in) :: gas_count, sink_count, ndim, n, ns
    real(c_double), intent(inout) :: x(ndim, n), v(ndim, n), acc(ndim, n)
    real(c_double), intent(inout) :: mass(n), u(n), dudt(n), h(n), rho(n), omega(n)
    real(c_double), intent(inout) :: pressure(n), sound_speed(n), alpha(n), alpha_u(n), divv(n)
    real(c_double), intent(inout) :: potential(n)
    integer(c_int), intent(inout) :: frozen(n)
    real(c_double), intent(inout) :: sink_x(ndim, ns), sink_v(ndim, ns), sink_acc(ndim, ns)
    real(c_double), intent(inout) :: sink_spin(3, ns), sink_torque(3, ns), sink_mass(ns)
    real(c_double), intent(inout) :: sink_radius(ns)
    real(c_double), intent(inout) :: sink_softening(ns), sink_potential(ns)
    real(c_double), intent(out) :: limits(3), energy
    integer(c_int), intent(out) :: h_iterations, status
    character(len=256), intent(out) :: message
    type(step_info_t) :: info
    integer :: stat, g, k

    limits = 0.0_c_double
    energy = 0.0_c_double
    h_iterations = 0
    if (.not. counts_fit(gas_count, n, sink_count, ns, stat, message)) then
      status = stat
      return
    end if
    g = gas_count
    k = sink_count
    call driver_derivatives(ndim, g, x(:, 1:g), v(:, 1:g), acc(:, 1:g), mass(1:g), u(1:g), &
                            dudt(1:g), h(1:g), rho(1:g), omega(1:g), pressure(1:g), &
                            sound_speed(1:g), alpha(1:g), alpha_u(1:g), divv(1:g), &
                            potential(1:g), frozen(1:g), k, sink_x(:, 1:k), sink_v(:, 1:k), &
                            sink_acc(:, 1:k), sink_spin(:, 1:k), sink_torque(:, 1:k), &
                            sink_mass(1:k), sink_radius(1:k), sink_softening(1:k), sink_potential(1:k), info, &
                            stat, message)
    status = stat
    limits = [info%dt_courant, info%dt_force, info%dt_gravity]
    energy = info%potential_energy
    h_iterations = info%h_iterations
  end subroutine derivatives

  !> One kick-drift-kick step of length dt of the gas and the sinks, in place
  !> (arrays and counts as for `derivatives`).
  subroutine step(dt, gas_count, sink_count, ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, &
                  pressure, sound_speed, alpha, alpha_u, divv, potential, frozen, ns, sink_x, &
                  sink_v, sink_acc, sink_spin, sink_torque, sink_mass, sink_radius, &
                  sink_softening, sink_potential, limits, energy, h_iterations, status, message)
    real(c_double), intent(in) :: dt
    integer(c_int), intent(in) :: gas_count, sink_count, ndim, n, ns
    real(c_double), intent(inout) :: x(ndim, n), v(ndim, n), acc(ndim, n)
    real(c_double), intent(inout) :: mass(n), u(n), dudt(n), h(n), rho(n), omega(n)
    real(c_double), intent(inout) :: pressure(n), sound_speed(n), alpha(n), alpha_u(n), divv(n)
    real(c_double), intent(inout) :: potential(n)
    integer(c_int), intent(inout) :: frozen(n)
    real(c_double), intent(inout) :: sink_x(ndim, ns), sink_v(ndim, ns), sink_acc(ndim, ns)
    real(c_double), intent(inout) :: sink_spin(3, ns), sink_torque(3, ns), sink_mass(ns)
    real(c_double), intent(inout) :: sink_radius(ns)
    real(c_double), intent(inout) :: sink_softening(ns), sink_potential(ns)
    real(c_double), intent(out) :: limits(3), energy
    integer(c_int), intent(out) :: h_iterations, status
    character(len=256), intent(out) :: message
    type(step_info_t) :: info
    integer :: stat, g, k
    integer(kind=8) :: clock_start, clock_end, clock_rate

    limits = 0.0_c_double
    energy = 0.0_c_double
    h_iterations = 0
    call system_clock(clock_start, clock_rate)
    if (.not. counts_fit(gas_count, n, sink_count, ns, stat, message)) then
      status = stat
      return
    end if
    g = gas_count
    k = sink_count
    call driver_step(dt, ndim, g, x(:, 1:g), v(:, 1:g), acc(:, 1:g), mass(1:g), u(1:g), &
                     dudt(1:g), h(1:g), rho(1:g), omega(1:g), pressure(1:g), sound_speed(1:g), &
                     alpha(1:g), alpha_u(1:g), divv(1:g), potential(1:g), frozen(1:g), k, &
                     sink_x(:, 1:k), sink_v(:, 1:k), sink_acc(:, 1:k), sink_spin(:, 1:k), &
                     sink_torque(:, 1:k), sink_mass(1:k), sink_radius(1:k), &
                     sink_softening(1:k), &
                     sink_potential(1:k), info, stat, message)
    call system_clock(clock_end)
    seconds_in_last_step = real(clock_end - clock_start, dp)/real(clock_rate, dp)
    status = stat
    limits = [info%dt_courant, info%dt_force, info%dt_gravity]
    energy = info%potential_energy
    h_iterations = info%h_iterations
  end subroutine step

  !> 0 <= gas_count <= n and 0 <= sink_count <= ns.
  logical function counts_fit(gas_count, n, sink_count, ns, stat, message) result(fits)
    integer(c_int), intent(in) :: gas_count, n, sink_count, ns
    integer, intent(out) :: stat
    character(len=*), intent(out) :: message
    fits = gas_count >= 0 .and. gas_count <= n .and. sink_count >= 0 .and. sink_count <= ns
    stat = SPH_OK
    message = ''
    if (.not. fits) call set_error(stat, message, SPH_ERR_INPUT, 'gas_count and sink_count '// &
                                   'must be between 0 and the length of their arrays')
  end function counts_fit

  !> Accretion onto the sinks right after a step: the sinks take mass,
  !> momentum and angular momentum in place; accreted(a) is the sink (1-based)
  !> particle a joined, 0 for none (the caller removes those particles).
  !> Arrays and counts as for `derivatives`.
  subroutine accrete(gas_count, sink_count, ndim, n, x, v, acc, mass, frozen, ns, sink_x, &
                     sink_v, sink_acc, sink_spin, sink_torque, sink_mass, sink_radius, &
                     sink_softening, accreted, count, status, message)
    integer(c_int), intent(in) :: gas_count, sink_count, ndim, n, ns
    real(c_double), intent(in) :: x(ndim, n), v(ndim, n), acc(ndim, n), mass(n)
    integer(c_int), intent(in) :: frozen(n)
    real(c_double), intent(inout) :: sink_x(ndim, ns), sink_v(ndim, ns), sink_acc(ndim, ns)
    real(c_double), intent(inout) :: sink_spin(3, ns), sink_torque(3, ns)
    real(c_double), intent(inout) :: sink_mass(ns), sink_radius(ns), sink_softening(ns)
    integer(c_int), intent(out) :: accreted(n), count, status
    character(len=256), intent(out) :: message
    integer :: stat, joined(n), total, g, k
    accreted = 0
    count = 0
    if (.not. counts_fit(gas_count, n, sink_count, ns, stat, message)) then
      status = stat
      return
    end if
    g = gas_count
    k = sink_count
    joined = 0
    call driver_accrete(ndim, g, x(:, 1:g), v(:, 1:g), acc(:, 1:g), mass(1:g), frozen(1:g), k, &
                        sink_x(:, 1:k), sink_v(:, 1:k), sink_acc(:, 1:k), sink_spin(:, 1:k), &
                        sink_torque(:, 1:k), sink_mass(1:k), sink_radius(1:k), &
                        sink_softening(1:k), joined(1:g), &
                        total, stat, message)
    accreted = joined
    count = total
    status = stat
  end subroutine accrete

  !> Special-relativistic initial conditions: N (into rho), the canonical
  !> momentum S and energy eps per baryon from v, u and the baryon numbers
  !> (`mass`), and the rates (acc = dS/dt, dudt = deps/dt).
  subroutine sr_derivatives(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                            sound_speed, alpha, alpha_u, divv, potential, frozen, momentum, &
                            energy, dt_courant, dt_force, h_iterations, status, message)
    integer(c_int), intent(in) :: ndim, n
    real(c_double), intent(inout) :: x(ndim, n), v(ndim, n), acc(ndim, n)
    real(c_double), intent(inout) :: mass(n), u(n), dudt(n), h(n), rho(n), omega(n)
    real(c_double), intent(inout) :: pressure(n), sound_speed(n), alpha(n), alpha_u(n), divv(n)
    real(c_double), intent(inout) :: potential(n)
    integer(c_int), intent(inout) :: frozen(n)
    real(c_double), intent(inout) :: momentum(ndim, n), energy(n)
    real(c_double), intent(out) :: dt_courant, dt_force
    integer(c_int), intent(out) :: h_iterations, status
    character(len=256), intent(out) :: message
    type(step_info_t) :: info
    integer :: stat

    call driver_sr_derivatives(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                               sound_speed, alpha, alpha_u, divv, potential, frozen, momentum, &
                               energy, info, stat, message)
    status = stat
    dt_courant = info%dt_courant
    dt_force = info%dt_force
    h_iterations = info%h_iterations
  end subroutine sr_derivatives

  !> One special-relativistic kick-drift-kick step of length dt, in place.
  subroutine sr_step(dt, ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                     sound_speed, alpha, alpha_u, divv, potential, frozen, momentum, energy, &
                     dt_courant, dt_force, h_iterations, absorbed, energy_released, status, &
                     message)
    real(c_double), intent(in) :: dt
    integer(c_int), intent(in) :: ndim, n
    real(c_double), intent(inout) :: x(ndim, n), v(ndim, n), acc(ndim, n)
    real(c_double), intent(inout) :: mass(n), u(n), dudt(n), h(n), rho(n), omega(n)
    real(c_double), intent(inout) :: pressure(n), sound_speed(n), alpha(n), alpha_u(n), divv(n)
    real(c_double), intent(inout) :: potential(n)
    integer(c_int), intent(inout) :: frozen(n)
    real(c_double), intent(inout) :: momentum(ndim, n), energy(n)
    real(c_double), intent(out) :: dt_courant, dt_force
    !> GR accretion radius: particles the drift took inside it (removed by
    !> the caller) and the energy the gas left gave up (sph_sr_step).
    integer(c_int), intent(out) :: absorbed
    real(c_double), intent(out) :: energy_released
    integer(c_int), intent(out) :: h_iterations, status
    character(len=256), intent(out) :: message
    type(step_info_t) :: info
    integer :: stat

    call driver_sr_step(dt, ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                        sound_speed, alpha, alpha_u, divv, potential, frozen, momentum, energy, &
                        info, stat, message)
    status = stat
    dt_courant = info%dt_courant
    dt_force = info%dt_force
    h_iterations = info%h_iterations
    absorbed = info%absorbed
    energy_released = info%energy_released
  end subroutine sr_step

  !> The rates and time-step limits of the current relativistic state again
  !> (S kept, and epsilon, or with keep_entropy /= 0 each particle's entropy),
  !> e.g. after particles left the run; energy_released as sph_sr_step's sr_rates.
  subroutine sr_rates(keep_entropy, ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                     sound_speed, alpha, alpha_u, divv, potential, frozen, momentum, energy, &
                     dt_courant, dt_force, h_iterations, energy_released, status, message)
    integer(c_int), intent(in) :: keep_entropy, ndim, n
    real(c_double), intent(inout) :: x(ndim, n), v(ndim, n), acc(ndim, n)
    real(c_double), intent(inout) :: mass(n), u(n), dudt(n), h(n), rho(n), omega(n)
    real(c_double), intent(inout) :: pressure(n), sound_speed(n), alpha(n), alpha_u(n), divv(n)
    real(c_double), intent(inout) :: potential(n)
    integer(c_int), intent(inout) :: frozen(n)
    real(c_double), intent(inout) :: momentum(ndim, n), energy(n)
    real(c_double), intent(out) :: dt_courant, dt_force
    integer(c_int), intent(out) :: h_iterations
    real(c_double), intent(out) :: energy_released
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    type(step_info_t) :: info
    integer :: stat

    call driver_sr_rates(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                        sound_speed, alpha, alpha_u, divv, potential, frozen, momentum, energy, &
                        keep_entropy /= 0, energy_released, info, stat, message)
    status = stat
    dt_courant = info%dt_courant
    dt_force = info%dt_force
    h_iterations = info%h_iterations
  end subroutine sr_rates

  !> Recovery of the primitives (v, u, P, gamma) from S, eps and N for an
  !> ideal gas of adiabatic index gas_gamma (for tests); `pressure` holds
  !> first guesses on entry.  `iterations` counts the root-find steps.
  subroutine sr_primitives(ndim, n, gas_gamma, momentum, energy, density, v, u, pressure, &
                           lorentz, iterations, status, message)
    integer(c_int), intent(in) :: ndim, n
    real(c_double), intent(in) :: gas_gamma
    real(c_double), intent(in) :: momentum(ndim, n), energy(n), density(n)
    real(c_double), intent(inout) :: v(ndim, n), u(n), pressure(n), lorentz(n)
    integer(c_int), intent(out) :: iterations(n)
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    integer :: stat
    integer :: used(n)
    message = ''
    if (.not. (gas_gamma > 1.0_c_double .and. gas_gamma <= 2.0_c_double)) then
      call set_error(stat, message, SPH_ERR_INPUT, 'gas_gamma must be in (1, 2]')
      status = stat
      return
    end if
    if (ndim < 1 .or. ndim > 3) then
      call set_error(stat, message, SPH_ERR_INPUT, 'ndim must be 1, 2 or 3')
      status = stat
      return
    end if
    call sr_recover_all(ndim, gas_gamma, n, momentum, energy, density, v, u, pressure, &
                        lorentz, used, stat, message)
    iterations = used
    status = stat
  end subroutine sr_primitives

  !> The metric at n points x (3, n) (for tests and the accretion boundary):
  !> g_mu_nu, g^mu_nu (index 1 = t), sqrt(-g), d g_mu_nu / d x^i and the
  !> spheroidal radius r.  metric = 0 Minkowski, 1 Schwarzschild, 2 Kerr, 3 moving frame.
  subroutine gr_metric(metric, mass, spin, frame_velocity, n, x, g, g_inverse, sqrt_minus_g, &
                       dg, radius, status, message)
    integer(c_int), intent(in) :: metric, n
    real(c_double), intent(in) :: mass, spin, frame_velocity(3), x(3, n)
    real(c_double), intent(out) :: g(4, 4, n), g_inverse(4, 4, n), sqrt_minus_g(n)
    real(c_double), intent(out) :: dg(4, 4, 3, n), radius(n)
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    type(metric_t) :: m
    real(dp) :: g_point(0:3, 0:3), inverse_point(0:3, 0:3), dg_point(0:3, 0:3, 3)
    integer :: a, stat
    g = 0.0_dp
    g_inverse = 0.0_dp
    sqrt_minus_g = 0.0_dp
    dg = 0.0_dp
    radius = 0.0_dp
    call metric_of(metric, mass, spin, frame_velocity, m, stat, message)
    status = stat
    if (stat /= SPH_OK) return
    do a = 1, n
      call metric_at(m, x(:, a), g_point, inverse_point, sqrt_minus_g(a))
      call metric_derivatives(m, x(:, a), dg_point)
      g(:, :, a) = g_point
      g_inverse(:, :, a) = inverse_point
      dg(:, :, :, a) = dg_point
      radius(a) = spheroidal_radius(m, x(:, a))
    end do
  end subroutine gr_metric

  !> Primitives (v, u, P, Theta) from S_i, epsilon and N* at positions x with
  !> the metric (for tests); `pressure` holds first guesses on entry.
  subroutine gr_primitives(metric, mass, spin, frame_velocity, gas_gamma, n, x, momentum, &
                           energy, density, v, u, pressure, theta, iterations, status, message)
    integer(c_int), intent(in) :: metric, n
    real(c_double), intent(in) :: mass, spin, frame_velocity(3), gas_gamma, x(3, n), momentum(3, n), energy(n)
    real(c_double), intent(in) :: density(n)
    real(c_double), intent(inout) :: v(3, n), u(n), pressure(n), theta(n)
    integer(c_int), intent(out) :: iterations(n), status
    character(len=256), intent(out) :: message
    type(metric_t) :: m
    real(dp) :: g_point(0:3, 0:3), inverse_point(0:3, 0:3), sqrt_g
    integer :: a, stat, failure, used
    iterations = 0
    call metric_of(metric, mass, spin, frame_velocity, m, stat, message)
    status = stat
    if (stat /= SPH_OK) return
    do a = 1, n
      call metric_at(m, x(:, a), g_point, inverse_point, sqrt_g)
      call gr_recover(inverse_point, sqrt_g, gas_gamma, momentum(:, a), energy(a), density(a), &
                      v(:, a), u(a), pressure(a), theta(a), failure, used)
      iterations(a) = used
      if (failure /= RECOVER_OK) then
        call recovery_failed(a, failure, status, message)
        return
      end if
    end do
  end subroutine gr_primitives

  !> v, u, P, Theta and epsilon from S_i, the entropy K = P / n^Gamma and N* at
  !> positions x (for tests; gr_recover_entropy); `theta` holds first guesses.
  subroutine gr_primitives_at_entropy(metric, mass, spin, frame_velocity, gas_gamma, n, x, &
                                      momentum, entropy, density, v, u, pressure, theta, &
                                      energy, status, message)
    integer(c_int), intent(in) :: metric, n
    real(c_double), intent(in) :: mass, spin, frame_velocity(3), gas_gamma, x(3, n)
    real(c_double), intent(in) :: momentum(3, n), entropy(n), density(n)
    real(c_double), intent(inout) :: v(3, n), u(n), pressure(n), theta(n), energy(n)
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    type(metric_t) :: m
    real(dp) :: g_point(0:3, 0:3), inverse_point(0:3, 0:3), sqrt_g
    integer :: a, stat, failure
    call metric_of(metric, mass, spin, frame_velocity, m, stat, message)
    status = stat
    if (stat /= SPH_OK) return
    do a = 1, n
      call metric_at(m, x(:, a), g_point, inverse_point, sqrt_g)
      call gr_recover_entropy(inverse_point, sqrt_g, gas_gamma, momentum(:, a), entropy(a), &
                              density(a), v(:, a), u(a), pressure(a), theta(a), energy(a), &
                              failure)
      if (failure /= RECOVER_OK) then
        call recovery_failed(a, failure, status, message)
        return
      end if
    end do
  end subroutine gr_primitives_at_entropy

  !> The error of gr_primitives and gr_primitives_at_entropy for particle a.
  subroutine recovery_failed(a, failure, status, message)
    integer, intent(in) :: a, failure
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    character(len=64) :: text
    integer :: stat
    write (text, '(a,i0,a,i0)') 'particle ', a, ': recovery failed with code ', failure
    call set_error(stat, message, SPH_ERR_INPUT, trim(text))
    status = stat
  end subroutine recovery_failed

  !> S_i, epsilon and Theta from v, u and N* at positions x (for tests).
  subroutine gr_conserved_values(metric, mass, spin, frame_velocity, gas_gamma, n, x, v, u, &
                                 density, momentum, energy, theta, status, message)
    integer(c_int), intent(in) :: metric, n
    real(c_double), intent(in) :: mass, spin, frame_velocity(3), gas_gamma, x(3, n), v(3, n), u(n), density(n)
    real(c_double), intent(out) :: momentum(3, n), energy(n), theta(n)
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    type(metric_t) :: m
    real(dp) :: g_point(0:3, 0:3), inverse_point(0:3, 0:3), sqrt_g
    integer :: a, stat, failure
    character(len=64) :: text
    momentum = 0.0_dp
    energy = 0.0_dp
    theta = 0.0_dp
    call metric_of(metric, mass, spin, frame_velocity, m, stat, message)
    status = stat
    if (stat /= SPH_OK) return
    do a = 1, n
      call metric_at(m, x(:, a), g_point, inverse_point, sqrt_g)
      call gr_conserved(g_point, sqrt_g, gas_gamma, v(:, a), u(a), density(a), momentum(:, a), &
                        energy(a), theta(a), failure)
      if (failure /= RECOVER_OK) then
        write (text, '(a,i0,a)') 'particle ', a, ': velocity not timelike in the metric'
        call set_error(stat, message, SPH_ERR_INPUT, trim(text))
        status = stat
        return
      end if
    end do
  end subroutine gr_conserved_values

  subroutine metric_of(metric, mass, spin, frame_velocity, m, status, message)
    integer(c_int), intent(in) :: metric
    real(c_double), intent(in) :: mass, spin, frame_velocity(3)
    type(metric_t), intent(out) :: m
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    status = SPH_OK
    message = ''
    m%kind = metric
    m%mass = mass
    m%spin = spin
    m%frame_velocity = frame_velocity
    if (metric < METRIC_MINKOWSKI .or. metric > METRIC_MOVING_FRAME) then
      call set_error(status, message, SPH_ERR_INPUT, 'unknown metric id')
    else if (.not. norm2(frame_velocity) < 1.0_dp) then
      call set_error(status, message, SPH_ERR_INPUT, 'frame_velocity must have |V| < 1')
    else if (is_curved(m) .and. .not. mass > 0.0_dp) then
      call set_error(status, message, SPH_ERR_INPUT, 'black_hole_mass must be positive')
    else if (.not. abs(spin) <= 1.0_dp) then
      call set_error(status, message, SPH_ERR_INPUT, 'black_hole_spin must be in [-1, 1]')
    end if
  end subroutine metric_of

  !> One part of a derivative evaluation alone, for the benchmarks: part 1 =
  !> both neighbour searches of a step, 2 = the h-rho solve, 3 = the force
  !> loop; `interactions` (part 1) counts the pairs of the force loop.
  subroutine evaluate_part(part, ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, &
                           pressure, sound_speed, alpha, alpha_u, divv, potential, frozen, &
                           interactions, status, message)
    integer(c_int), intent(in) :: part, ndim, n
    real(c_double), intent(inout) :: x(ndim, n), v(ndim, n), acc(ndim, n)
    real(c_double), intent(inout) :: mass(n), u(n), dudt(n), h(n), rho(n), omega(n)
    real(c_double), intent(inout) :: pressure(n), sound_speed(n), alpha(n), alpha_u(n), divv(n)
    real(c_double), intent(inout) :: potential(n)
    integer(c_int), intent(inout) :: frozen(n)
    real(c_double), intent(out) :: interactions
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    integer(kind=8) :: pairs
    integer :: stat

    call driver_part(part, ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                     sound_speed, alpha, alpha_u, divv, potential, frozen, pairs, stat, message)
    status = stat
    interactions = real(pairs, c_double)
  end subroutine evaluate_part

  !> Wall time of the last `step` call, measured inside the core.
  function last_step_seconds() result(seconds)
    real(c_double) :: seconds
    seconds = seconds_in_last_step
  end function last_step_seconds

  !> W, dW/dr and dW/dh of a kernel at separations r and smoothing length h.
  subroutine kernel_values(kernel, ndim, m, r, h, w, dwdr, dwdh, status, message)
    integer(c_int), intent(in) :: kernel, ndim, m
    real(c_double), intent(in) :: r(m), h
    real(c_double), intent(out) :: w(m), dwdr(m), dwdh(m)
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    integer :: i, stat
    w = 0.0_c_double
    dwdr = 0.0_c_double
    dwdh = 0.0_c_double
    stat = SPH_OK
    message = ''
    if (.not. kernel_is_valid(kernel)) then
      call set_error(stat, message, SPH_ERR_INPUT, 'unknown kernel id')
    else if (ndim < 1 .or. ndim > 3) then
      call set_error(stat, message, SPH_ERR_INPUT, 'ndim must be 1, 2 or 3')
    else if (.not. h > 0.0_c_double) then
      call set_error(stat, message, SPH_ERR_INPUT, 'h must be positive')
    end if
    status = stat
    if (stat /= SPH_OK) return
    do i = 1, m
      w(i) = kernel_w(kernel, ndim, r(i), h)
      dwdr(i) = kernel_dwdr(kernel, ndim, r(i), h)
      dwdh(i) = kernel_dwdh(kernel, ndim, r(i), h)
    end do
  end subroutine kernel_values

  !> phi~(q) and phi~'(q) of the kernel-softened potential (sph_softening):
  !> phi(r, h) = phi~(r/h) / h per unit G and mass, d phi/dr = phi~'(r/h) / h^2.
  subroutine softened_kernel(kernel, m, q, potential, force, status, message)
    integer(c_int), intent(in) :: kernel, m
    real(c_double), intent(in) :: q(m)
    real(c_double), intent(out) :: potential(m), force(m)
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    integer :: i, stat
    potential = 0.0_c_double
    force = 0.0_c_double
    stat = SPH_OK
    message = ''
    if (.not. kernel_is_valid(kernel)) then
      call set_error(stat, message, SPH_ERR_INPUT, 'unknown kernel id')
    else if (.not. all(q >= 0.0_c_double)) then
      call set_error(stat, message, SPH_ERR_INPUT, 'q must be non-negative')
    end if
    status = stat
    if (stat /= SPH_OK) return
    do i = 1, m
      call softened_shapes(kernel, q(i), potential(i), force(i))
    end do
  end subroutine softened_kernel

  !> Self-gravity of particles x (3, n) with masses, softening lengths and
  !> zeta/Omega terms by the tree of sph_gravity_tree, alone (tests and
  !> benchmarks): acceleration and potential per unit mass; `counts` =
  !> nodes, leaves, multipole interactions, particle pairs summed directly.
  !> Only the particles with wanted /= 0 get their field (the others zero).
  subroutine gravity_field(n, x, mass, softening, zeta_over_omega, wanted, kernel, constant, &
                           opening_angle, acc, potential, counts, status, message)
    integer(c_int), intent(in) :: n, kernel
    real(c_double), intent(in) :: x(3, n), mass(n), softening(n), zeta_over_omega(n)
    integer(c_int), intent(in) :: wanted(n)
    real(c_double), intent(in) :: constant, opening_angle
    real(c_double), intent(out) :: acc(3, n), potential(n), counts(4)
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    type(gravity_tree_t) :: tree
    type(gravity_settings_t) :: settings
    type(gravity_stats_t) :: stats
    integer :: stat
    acc = 0.0_c_double
    potential = 0.0_c_double
    counts = 0.0_c_double
    message = ''
    if (.not. (all(mass > 0.0_c_double) .and. all(softening > 0.0_c_double))) then
      call set_error(stat, message, SPH_ERR_INPUT, 'masses and softening lengths must be positive')
      status = stat
      return
    end if
    settings = gravity_settings_t(kernel=kernel, constant=constant, opening_angle=opening_angle)
    if (all(wanted /= 0)) then
      call compute_gravity(tree, settings, n, x, mass, softening, zeta_over_omega, acc, &
                           potential, stats, stat, message)
    else
      call compute_gravity(tree, settings, n, x, mass, softening, zeta_over_omega, acc, &
                           potential, stats, stat, message, wanted=wanted /= 0)
    end if
    status = stat
    counts = [real(stats%nodes, c_double), real(stats%leaves, c_double), &
              real(stats%multipole_interactions, c_double), &
              real(stats%particle_interactions, c_double)]
  end subroutine gravity_field

  !> The exact sum of `values` (sph_exact_sum), taken in `parts` contiguous
  !> parts that are then merged (as threads or MPI ranks would).
  function exact_total(n, values, parts) result(total)
    integer(c_int), intent(in) :: n, parts
    real(c_double), intent(in) :: values(n)
    real(c_double) :: total
    type(exact_sum_t) :: whole, part
    integer :: p, k, first, last, count
    count = max(parts, 1)
    do p = 1, count
      first = (p - 1)*n/count + 1
      last = p*n/count
      part = exact_sum_t()
      do k = first, last
        call exact_add(part, values(k))
      end do
      call exact_merge(whole, part)
    end do
    total = exact_value(whole)
  end function exact_total

  !> Morton (Z-curve) order of the positions x(1:ndim, :): order(k) is the
  !> (1-based) index of the particle to store k-th (sph_ordering).
  subroutine morton_order(ndim, n, x, order)
    integer(c_int), intent(in) :: ndim, n
    real(c_double), intent(in) :: x(ndim, n)
    integer(c_int), intent(out) :: order(n)
    call sort_morton(ndim, n, x, order)
  end subroutine morton_order

  !> Support radius of a kernel in units of h (0 for an unknown kernel).
  function support_radius(kernel) result(radius)
    integer(c_int), intent(in) :: kernel
    real(c_double) :: radius
    radius = 0.0_c_double
    if (kernel_is_valid(kernel)) radius = kernel_support(kernel)
  end function support_radius

  !> Neighbours of every particle, with the boundaries of the configured
  !> options, for tests: 1-based indices and mirror flags.  pair = 0: every b
  !> with r < support h_a (the density search); pair /= 0: every b with
  !> r < support max(h_a, h_b) (the force loop's search).
  subroutine neighbour_lists(ndim, n, x, h, support, pair, capacity, counts, indices, flips, &
                             status, message)
    integer(c_int), intent(in) :: ndim, n, pair, capacity
    real(c_double), intent(in) :: x(ndim, n), h(n), support
    integer(c_int), intent(out) :: counts(n), indices(capacity, n), flips(capacity, n)
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    type(sph_options_t) :: opt
    type(cell_grid_t) :: grid
    type(neighbour_list_t) :: list
    real(dp) :: pos(3)
    integer :: a, stat, found

    counts = 0
    indices = 0
    flips = 0
    opt = driver_options()
    if (ndim /= opt%ndim) then
      call set_error(stat, message, SPH_ERR_INPUT, 'array dimension differs from ndim')
      status = stat
      return
    end if
    if (pair /= 0) then
      call build_grid(grid, opt, n, x, 0.5_dp*support*minval(h), stat, message, h, support)
    else
      call build_grid(grid, opt, n, x, 0.5_dp*support*maxval(h), stat, message)
    end if
    if (stat == SPH_OK) call check_search_radius(grid, support*maxval(h), stat, message)
    status = stat
    if (stat /= SPH_OK) return
    call reserve_list(list, 64)
    do a = 1, n
      pos = 0.0_dp
      pos(1:ndim) = x(:, a)
      if (pair /= 0) then
        call find_neighbours(grid, pos, 0.0_dp, a, list, h_self=h(a), support=support)
      else
        call find_neighbours(grid, pos, support*h(a), a, list)
      end if
      found = list%count
      counts(a) = found
      if (found > capacity) then
        call set_error(stat, message, SPH_ERR_INPUT, 'neighbour capacity exceeded')
        status = stat
        return
      end if
      indices(1:found, a) = list%index(1:found)
      flips(1:found, a) = list%flip(1:found)
    end do
  end subroutine neighbour_lists

  !> Gradient of `field` at fixed h and given volumes, with the configured
  !> kernel and boundaries: method 1 = kernel gradient, 2 = matrix gradient.
  subroutine gradient_estimate(ndim, n, x, h, volume, field, method, gradient, status, &
                               message)
    integer(c_int), intent(in) :: ndim, n, method
    real(c_double), intent(in) :: x(ndim, n), h(n), volume(n), field(n)
    real(c_double), intent(out) :: gradient(ndim, n)
    integer(c_int), intent(out) :: status
    character(len=256), intent(out) :: message
    type(sph_options_t) :: opt
    integer :: stat
    gradient = 0.0_c_double
    message = ''
    opt = driver_options()
    if (ndim /= opt%ndim) then
      call set_error(stat, message, SPH_ERR_INPUT, 'array dimension differs from ndim')
    else if (method /= 1 .and. method /= 2) then
      call set_error(stat, message, SPH_ERR_INPUT, 'unknown gradient method')
    else if (.not. (all(h > 0.0_c_double) .and. all(volume > 0.0_c_double))) then
      call set_error(stat, message, SPH_ERR_INPUT, 'h and volumes must be positive')
    else
      call field_gradient(opt, method, n, x, h, volume, field, gradient, stat, message)
    end if
    status = stat
  end subroutine gradient_estimate

  !> Copy an array through the Fortran side (proves float64 survives intact).
  subroutine copy_array(n, source, destination)
    integer(c_int), intent(in) :: n
    real(c_double), intent(in) :: source(n)
    real(c_double), intent(out) :: destination(n)
    destination = source
  end subroutine copy_array

  !> Set the number of OpenMP threads used by the core.
  subroutine set_threads(nthreads)
    integer(c_int), intent(in) :: nthreads
    !$ if (nthreads >= 1) call omp_set_num_threads(nthreads)
  end subroutine set_threads

  !> Threads a step of `gas_count` gas particles uses under the active
  !> options when `requested` are set (sph_threads).
  subroutine step_threads(gas_count, requested, nthreads)
    integer(c_int), intent(in) :: gas_count, requested
    integer(c_int), intent(out) :: nthreads
    nthreads = team_size(driver_options(), requested, gas_count)
  end subroutine step_threads

  !> Number of OpenMP threads the core will use (1 without OpenMP).
  subroutine max_threads(nthreads)
    integer(c_int), intent(out) :: nthreads
    nthreads = 1
    !$ nthreads = omp_get_max_threads()
  end subroutine max_threads
end module api
