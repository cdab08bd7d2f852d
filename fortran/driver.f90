!> The core's entry points in Fortran terms: it holds the active options and
!> binds the caller's arrays to a particle state for the integrator.  The
!> f2py layer (api.f90) and the sphcore program both call these routines.
module sph_driver
  use sph_kinds, only: dp
  use sph_errors, only: SPH_OK, SPH_ERR_INPUT, set_error
  use sph_config, only: sph_options_t, validate_options, PHYSICS_NEWTONIAN
  use sph_step, only: particle_state_t, step_info_t, halo_exchanger_t, check_state, &
                      evaluate_derivatives, advance, evaluate_part, accrete_gas
  use sph_point_masses, only: sink_state_t, check_sinks
  use sph_sr_step, only: sr_initialise, sr_advance, sr_rates
  use sph_threads, only: team_t, enter_team, leave_team
  implicit none
  private

  public :: driver_configure, driver_options, driver_derivatives, driver_step, driver_part
  public :: driver_sr_derivatives, driver_sr_step, driver_sr_rates, driver_accrete

  type(sph_options_t), save :: active_options
  logical, save :: configured = .false.

contains

  !> Validate and activate a set of options.
  subroutine driver_configure(opt, status, message)
    type(sph_options_t), intent(in) :: opt
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    call validate_options(opt, status, message)
    if (status /= SPH_OK) return
    active_options = opt
    configured = .true.
  end subroutine driver_configure

  !> The active options (defaults when nothing was configured).
  function driver_options() result(opt)
    type(sph_options_t) :: opt
    opt = active_options
  end function driver_options

  !> Density, EOS and forces of the given state (initial conditions), and the
  !> accelerations of the sinks sink_* (sph_point_masses; ns may be 0).
  subroutine driver_derivatives(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, &
                                pressure, sound_speed, alpha, alpha_u, divv, potential, frozen, &
                                ns, sink_x, sink_v, sink_acc, sink_spin, sink_torque, &
                                sink_mass, sink_radius, sink_softening, sink_potential, &
                                info, status, message, halo, exchanger)
    integer, intent(in) :: ndim, n, ns
    real(dp), intent(inout), target, contiguous :: x(:, :), v(:, :), acc(:, :)
    real(dp), intent(inout), target, contiguous :: mass(:), u(:), dudt(:), h(:), rho(:), &
                                                   omega(:), pressure(:), sound_speed(:), &
                                                   alpha(:), alpha_u(:), divv(:), &
                                                   potential(:)
    integer, intent(inout), target, contiguous :: frozen(:)
    real(dp), intent(inout), target, contiguous :: sink_x(:, :), sink_v(:, :), sink_acc(:, :), &
                                                   sink_spin(:, :), sink_torque(:, :), &
                                                   sink_mass(:), sink_radius(:), &
                                                   sink_softening(:), sink_potential(:)
    type(step_info_t), intent(out) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    !> sphcore with MPI: the last `halo` particles are copies owned by other
    !> processes, and `exchanger` keeps them up to date (sph_step).
    integer, intent(in), optional :: halo
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    type(particle_state_t) :: s
    type(team_t) :: team
    type(sink_state_t) :: sinks

    call bind_state(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                    sound_speed, alpha, alpha_u, divv, potential, frozen, s, status, message)
    if (status /= SPH_OK) return
    call bind_sinks(ns, sink_x, sink_v, sink_acc, sink_spin, sink_torque, sink_mass, &
                    sink_radius, sink_softening, sink_potential, sinks)
    call require_newtonian(status, message)
    if (status /= SPH_OK) return
    ! Distributed, one rank may hold no particle: the run as a whole must.
    if (.not. present(exchanger)) call require_something(n, ns, status, message)
    if (present(halo)) s%halo = halo
    if (status == SPH_OK) call check_state(active_options, s, status, message)
    if (status == SPH_OK) call check_sinks(active_options, sinks, status, message)
    ! Distributed, a bad particle is on one rank: all must learn of it here.
    if (present(exchanger)) call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    call enter_team(active_options, n, team)
    call evaluate_derivatives(active_options, s, sinks, s%v, s%u, info, status, message, &
                              exchanger)
    call leave_team(team)

  end subroutine driver_derivatives

  !> Advance the state (gas and sinks) by one leapfrog step of length dt.
  subroutine driver_step(dt, ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                         sound_speed, alpha, alpha_u, divv, potential, frozen, ns, sink_x, &
                         sink_v, sink_acc, sink_spin, sink_torque, sink_mass, sink_radius, &
                         sink_softening, sink_potential, info, status, message, halo, exchanger)
    real(dp), intent(in) :: dt
    integer, intent(in) :: ndim, n, ns
    real(dp), intent(inout), target, contiguous :: x(:, :), v(:, :), acc(:, :)
    real(dp), intent(inout), target, contiguous :: mass(:), u(:), dudt(:), h(:), rho(:), &
                                                   omega(:), pressure(:), sound_speed(:), &
                                                   alpha(:), alpha_u(:), divv(:), &
                                                   potential(:)
    integer, intent(inout), target, contiguous :: frozen(:)
    real(dp), intent(inout), target, contiguous :: sink_x(:, :), sink_v(:, :), sink_acc(:, :), &
                                                   sink_spin(:, :), sink_torque(:, :), &
                                                   sink_mass(:), sink_radius(:), &
                                                   sink_softening(:), sink_potential(:)
    type(step_info_t), intent(out) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    !> sphcore with MPI: the last `halo` particles are copies owned by other
    !> processes, and `exchanger` keeps them up to date (sph_step).
    integer, intent(in), optional :: halo
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    type(particle_state_t) :: s
    type(team_t) :: team
    type(sink_state_t) :: sinks

    call bind_state(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                    sound_speed, alpha, alpha_u, divv, potential, frozen, s, status, message)
    if (status /= SPH_OK) return
    call bind_sinks(ns, sink_x, sink_v, sink_acc, sink_spin, sink_torque, sink_mass, &
                    sink_radius, sink_softening, sink_potential, sinks)
    call require_newtonian(status, message)
    if (status /= SPH_OK) return
    ! Distributed, one rank may hold no particle: the run as a whole must.
    if (.not. present(exchanger)) call require_something(n, ns, status, message)
    if (present(exchanger)) call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    if (present(halo)) s%halo = halo
    call enter_team(active_options, n, team)
    call advance(active_options, s, sinks, dt, info, status, message, exchanger)
    call leave_team(team)
  end subroutine driver_step

  !> Accretion of gas onto the sinks after a step (sph_point_masses): the
  !> sinks take the accreted mass, momentum and angular momentum in place;
  !> accreted(a) is the sink particle a joined (0: none), and the caller
  !> removes those particles before the next step.
  subroutine driver_accrete(ndim, n, x, v, acc, mass, frozen, ns, sink_x, sink_v, sink_acc, &
                            sink_spin, sink_torque, sink_mass, sink_radius, sink_softening, &
                            accreted, count, status, message, exchanger)
    integer, intent(in) :: ndim, n, ns
    real(dp), intent(in) :: x(:, :), v(:, :), acc(:, :), mass(:)
    integer, intent(in) :: frozen(:)
    real(dp), intent(inout), target, contiguous :: sink_x(:, :), sink_v(:, :), sink_acc(:, :), &
                                                   sink_spin(:, :), sink_torque(:, :), &
                                                   sink_mass(:), sink_radius(:), &
                                                   sink_softening(:)
    integer, intent(out) :: accreted(:), count
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    !> sphcore with MPI: the sums over the accreted gas span the processes.
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    type(sink_state_t) :: sinks
    status = SPH_OK
    message = ''
    accreted(1:n) = 0
    count = 0
    if (.not. configured) then
      call set_error(status, message, SPH_ERR_INPUT, 'the core was not configured')
      return
    end if
    if (ndim /= active_options%ndim) then
      call set_error(status, message, SPH_ERR_INPUT, &
                     'array dimension differs from the configured ndim')
      return
    end if
    sinks%n = ns
    sinks%x => sink_x
    sinks%v => sink_v
    sinks%acc => sink_acc
    sinks%spin => sink_spin
    sinks%torque => sink_torque
    sinks%mass => sink_mass
    sinks%radius => sink_radius
    sinks%softening => sink_softening
    call accrete_gas(active_options, n, x, v, acc, mass, frozen, sinks, accreted, count, &
                     status, message, exchanger)
  end subroutine driver_accrete

  !> Special-relativistic initial conditions: from the primitives v, u (rest
  !> frame) and baryon numbers `mass`, sum N (into rho) and set the canonical
  !> momentum and energy per baryon, then the rates (acc = dS/dt,
  !> dudt = deps/dt).  See sph_sr_step for the meaning of every array.
  subroutine driver_sr_derivatives(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, &
                                   pressure, sound_speed, alpha, alpha_u, divv, potential, frozen, &
                                   momentum, energy, info, status, message, halo, exchanger)
    integer, intent(in) :: ndim, n
    real(dp), intent(inout), target, contiguous :: x(:, :), v(:, :), acc(:, :)
    real(dp), intent(inout), target, contiguous :: mass(:), u(:), dudt(:), h(:), rho(:), &
                                                   omega(:), pressure(:), sound_speed(:), &
                                                   alpha(:), alpha_u(:), divv(:), &
                                                   potential(:)
    integer, intent(inout), target, contiguous :: frozen(:)
    real(dp), intent(inout) :: momentum(:, :), energy(:)
    type(step_info_t), intent(out) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    !> As for driver_derivatives (sphcore with MPI).
    integer, intent(in), optional :: halo
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    type(particle_state_t) :: s
    type(team_t) :: team

    call bind_state(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                    sound_speed, alpha, alpha_u, divv, potential, frozen, s, status, message)
    if (status /= SPH_OK) return
    if (.not. present(exchanger)) call require_something(n, 0, status, message)
    if (status /= SPH_OK) return
    if (present(halo)) s%halo = halo
    call enter_team(active_options, n, team)
    call sr_initialise(active_options, s, momentum, energy, info, status, message, exchanger)
    call leave_team(team)
  end subroutine driver_sr_derivatives

  !> One special-relativistic leapfrog step of length dt.
  subroutine driver_sr_step(dt, ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                            sound_speed, alpha, alpha_u, divv, potential, frozen, momentum, energy, &
                            info, status, message, halo, exchanger)
    real(dp), intent(in) :: dt
    integer, intent(in) :: ndim, n
    real(dp), intent(inout), target, contiguous :: x(:, :), v(:, :), acc(:, :)
    real(dp), intent(inout), target, contiguous :: mass(:), u(:), dudt(:), h(:), rho(:), &
                                                   omega(:), pressure(:), sound_speed(:), &
                                                   alpha(:), alpha_u(:), divv(:), &
                                                   potential(:)
    integer, intent(inout), target, contiguous :: frozen(:)
    real(dp), intent(inout) :: momentum(:, :), energy(:)
    type(step_info_t), intent(out) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    !> As for driver_step (sphcore with MPI).
    integer, intent(in), optional :: halo
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    type(particle_state_t) :: s
    type(team_t) :: team

    call bind_state(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                    sound_speed, alpha, alpha_u, divv, potential, frozen, s, status, message)
    if (status /= SPH_OK) return
    if (.not. present(exchanger)) call require_something(n, 0, status, message)
    if (status /= SPH_OK) return
    if (present(halo)) s%halo = halo
    call enter_team(active_options, n, team)
    call sr_advance(active_options, s, momentum, energy, dt, info, status, message, exchanger)
    call leave_team(team)
  end subroutine driver_sr_step

  !> The relativistic rates of the current state again (sph_sr_step's sr_rates;
  !> keep_entropy and energy_released as there).
  subroutine driver_sr_rates(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                            sound_speed, alpha, alpha_u, divv, potential, frozen, momentum, energy, &
                            keep_entropy, energy_released, info, status, message, halo, &
                            exchanger)
    integer, intent(in) :: ndim, n
    real(dp), intent(inout), target, contiguous :: x(:, :), v(:, :), acc(:, :)
    real(dp), intent(inout), target, contiguous :: mass(:), u(:), dudt(:), h(:), rho(:), &
                                                   omega(:), pressure(:), sound_speed(:), &
                                                   alpha(:), alpha_u(:), divv(:), &
                                                   potential(:)
    integer, intent(inout), target, contiguous :: frozen(:)
    real(dp), intent(inout) :: momentum(:, :), energy(:)
    logical, intent(in) :: keep_entropy
    real(dp), intent(out) :: energy_released
    type(step_info_t), intent(out) :: info
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    !> As for driver_derivatives (sphcore with MPI).
    integer, intent(in), optional :: halo
    class(halo_exchanger_t), intent(inout), optional :: exchanger
    type(particle_state_t) :: s
    type(team_t) :: team

    energy_released = 0.0_dp
    call bind_state(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                    sound_speed, alpha, alpha_u, divv, potential, frozen, s, status, message)
    if (status /= SPH_OK) return
    if (.not. present(exchanger)) call require_something(n, 0, status, message)
    if (status /= SPH_OK) return
    if (present(halo)) s%halo = halo
    call enter_team(active_options, n, team)
    call sr_rates(active_options, s, momentum, energy, keep_entropy, energy_released, info, &
                  status, message, exchanger)
    call leave_team(team)
  end subroutine driver_sr_rates

  !> A run needs gas particles or sinks (point masses alone are an N-body run).
  subroutine require_something(n, ns, status, message)
    integer, intent(in) :: n, ns
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    status = SPH_OK
    message = ''
    if (n < 1 .and. ns < 1) call set_error(status, message, SPH_ERR_INPUT, &
                                           'need at least one particle or sink')
  end subroutine require_something

  !> The Newtonian entry points refuse a relativistic configuration.
  subroutine require_newtonian(status, message)
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    status = SPH_OK
    message = ''
    if (active_options%physics /= PHYSICS_NEWTONIAN) &
      call set_error(status, message, SPH_ERR_INPUT, 'the core is configured for '// &
                     'physics = special-relativistic: use the relativistic entry points')
  end subroutine require_newtonian

  !> One part of a derivative evaluation alone (benchmarks; see evaluate_part).
  subroutine driver_part(part, ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                         sound_speed, alpha, alpha_u, divv, potential, frozen, interactions, status, &
                         message)
    integer, intent(in) :: part, ndim, n
    real(dp), intent(inout), target, contiguous :: x(:, :), v(:, :), acc(:, :)
    real(dp), intent(inout), target, contiguous :: mass(:), u(:), dudt(:), h(:), rho(:), &
                                                   omega(:), pressure(:), sound_speed(:), &
                                                   alpha(:), alpha_u(:), divv(:), &
                                                   potential(:)
    integer, intent(inout), target, contiguous :: frozen(:)
    integer(kind=8), intent(out) :: interactions
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    type(particle_state_t) :: s
    type(team_t) :: team

    interactions = 0
    call bind_state(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                    sound_speed, alpha, alpha_u, divv, potential, frozen, s, status, message)
    if (status /= SPH_OK) return
    call require_newtonian(status, message)
    if (status /= SPH_OK) return
    call require_something(n, 0, status, message)
    if (status /= SPH_OK) return
    call enter_team(active_options, n, team)
    call evaluate_part(active_options, s, part, interactions, status, message)
    call leave_team(team)
  end subroutine driver_part

  subroutine bind_sinks(ns, sink_x, sink_v, sink_acc, sink_spin, sink_torque, sink_mass, &
                        sink_radius, sink_softening, sink_potential, sinks)
    integer, intent(in) :: ns
    real(dp), intent(in), target, contiguous :: sink_x(:, :), sink_v(:, :), sink_acc(:, :), &
                                                sink_spin(:, :), sink_torque(:, :), &
                                                sink_mass(:), sink_radius(:), &
                                                sink_softening(:), sink_potential(:)
    type(sink_state_t), intent(out) :: sinks
    sinks%n = ns
    sinks%x => sink_x
    sinks%v => sink_v
    sinks%acc => sink_acc
    sinks%spin => sink_spin
    sinks%torque => sink_torque
    sinks%mass => sink_mass
    sinks%radius => sink_radius
    sinks%softening => sink_softening
    sinks%potential => sink_potential
  end subroutine bind_sinks

  subroutine bind_state(ndim, n, x, v, acc, mass, u, dudt, h, rho, omega, pressure, &
                        sound_speed, alpha, alpha_u, divv, potential, frozen, s, status, message)
    integer, intent(in) :: ndim, n
    real(dp), intent(in), target, contiguous :: x(:, :), v(:, :), acc(:, :)
    real(dp), intent(in), target, contiguous :: mass(:), u(:), dudt(:), h(:), rho(:), &
                                                omega(:), pressure(:), sound_speed(:), &
                                                alpha(:), alpha_u(:), divv(:), &
                                                potential(:)
    integer, intent(in), target, contiguous :: frozen(:)
    type(particle_state_t), intent(out) :: s
    integer, intent(out) :: status
    character(len=*), intent(out) :: message

    status = SPH_OK
    message = ''
    if (.not. configured) then
      call set_error(status, message, SPH_ERR_INPUT, 'the core was not configured')
      return
    end if
    if (ndim /= active_options%ndim) then
      call set_error(status, message, SPH_ERR_INPUT, &
                     'array dimension differs from the configured ndim')
      return
    end if
    if (n < 0) then
      call set_error(status, message, SPH_ERR_INPUT, 'negative particle number')
      return
    end if
    s%n = n
    s%x => x
    s%v => v
    s%acc => acc
    s%mass => mass
    s%u => u
    s%dudt => dudt
    s%h => h
    s%rho => rho
    s%omega => omega
    s%pressure => pressure
    s%sound_speed => sound_speed
    s%alpha => alpha
    s%alpha_u => alpha_u
    s%divv => divv
    s%potential => potential
    s%frozen => frozen
  end subroutine bind_state
end module sph_driver
