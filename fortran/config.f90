!> Run-time options of the core, gathered in one derived type, and their
!> validation.  The API layer fills an `sph_options_t` from plain scalars.
module sph_config
  use sph_kinds, only: dp
  use sph_errors, only: SPH_OK, SPH_ERR_INPUT, set_error
  use sph_kernels, only: kernel_is_valid, kernel_support
  use sph_metric, only: METRIC_MINKOWSKI, METRIC_SCHWARZSCHILD, METRIC_KERR, METRIC_MOVING_FRAME
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  implicit none
  private

  !> Equations of motion.
  integer, parameter, public :: FORM_VARIATIONAL = 1  !< grad-h, Price (2012) / seed lecture
  integer, parameter, public :: FORM_VANILLA = 2      !< symmetrised, kernel-averaged gradients
  !> Largest neighbour number an eta may imply: beyond it a step costs
  !> minutes for nothing (MAGMA2 uses about 300 in 3D, PHANTOM's C6 up to ~500).
  real(dp), parameter, public :: MAX_NEIGHBOURS = 1000.0_dp

  !> Viscosity steering.
  integer, parameter, public :: AV_SWITCH_NONE = 0
  integer, parameter, public :: AV_SWITCH_MORRIS_MONAGHAN = 1  !< Morris & Monaghan (1997)
  integer, parameter, public :: AV_SWITCH_CULLEN_DEHNEN = 2    !< Cullen & Dehnen (2010)
  !> Cullen & Dehnen (2010) with an entropy-violation trigger after the idea
  !> of Rosswog (2020, MAGMA2); coefficients ours (see sph_step).
  integer, parameter, public :: AV_SWITCH_ENTROPY = 3
  !> AV_SWITCH_ENTROPY plus a noise trigger after the idea of Rosswog (2015);
  !> coefficients ours (see sph_step).
  integer, parameter, public :: AV_SWITCH_ENTROPY_NOISE = 4
  !> The entropy trigger of Rosswog (2020, ApJ 898, 60) as published: alpha
  !> from the entropy violation alone, decaying to alpha_min (sph_step).
  integer, parameter, public :: AV_SWITCH_ROSSWOG2020 = 5

  !> Conductivity steering.
  integer, parameter, public :: COND_SWITCH_NONE = 0   !< constant alpha_u
  integer, parameter, public :: COND_SWITCH_PRICE = 1  !< Price (2008), sec. 4.2

  !> Signal speed of the conductivity (sph_hydro).
  !> Price (2008): v_sig,u = sqrt(|P_a - P_b| / rho_ab).
  integer, parameter, public :: COND_SIGNAL_PRICE = 1
  !> Ours: v_sig,u = |P_a - P_b| / (rho_ab c_ab), equal to Price's where
  !> |P_a - P_b| = rho_ab c_ab^2 and linear in the pressure difference, so its
  !> gain stays finite in pressure equilibrium, where Price's
  !> d v_sig,u / d(P_a - P_b) diverges and round-off differences drive heat flow.
  integer, parameter, public :: COND_SIGNAL_LINEAR = 2
  !> |v_ab . e_ab| (Wadsley, Veeravalli & Couchman 2008; PHANTOM's choice with
  !> self-gravity, Price et al. 2018): zero in hydrostatic equilibrium, where
  !> pressure-driven signal speeds carry heat from a star's hot core outwards
  !> (measured: an n = 1 polytrope's central density 0.75 -> 3.2 in 10
  !> dynamical times with price2008, stable with this one).
  integer, parameter, public :: COND_SIGNAL_VELOCITY = 3
  !> Ours: max(-v_ab . e_ab, 0) + |P_a - P_b| / (rho_ab c_ab), the approach
  !> speed of compressing pairs plus the linear pressure signal.  On at shocks
  !> and where pressures are out of balance (a blast's hot spot, the start-up
  !> of a shock tube's contact), off at contacts in pressure equilibrium and
  !> in expansions, where |v_ab . e_ab| conducts and smears a rarefaction fan;
  !> linear in the pressure difference, so a small blip drives little heat
  !> flow (Price's sqrt does: its gain diverges as P_a - P_b -> 0).
  integer, parameter, public :: COND_SIGNAL_APPROACH_LINEAR = 4

  !> Gradient estimate in the equations of motion and dissipation terms.
  integer, parameter, public :: GRADIENT_KERNEL = 1  !< kernel gradients with grad-h factors
  integer, parameter, public :: GRADIENT_MATRIX = 2  !< integral approach (Garcia-Senz et al. 2012)

  !> Volume element V_a = X_a / sum_b X_b W_ab(h_a).
  integer, parameter, public :: VOLUME_MASS = 1      !< X = m: V = m / rho (standard)
  integer, parameter, public :: VOLUME_PRESSURE = 2  !< X = P^k (Rosswog 2015; Hopkins 2013)

  !> Dissipation of the special-relativistic core (sph_sr_hydro).
  !> A viscous pressure on the jump of the projected canonical momentum S*:
  integer, parameter, public :: SR_DISSIPATION_PRESSURE = 1
  !> Chow & Monaghan (1997) / Rosswog (2010): the jumps of S* and epsilon*
  !> in the momentum and the energy equation, kernel-averaged gradients:
  integer, parameter, public :: SR_DISSIPATION_JUMP = 2

  !> Thermal variable of general-relativistic gas (sph_sr_step).
  !> The canonical energy epsilon: sum nu epsilon conserved to round-off.
  integer, parameter, public :: ENERGY_VARIABLE_ENERGY = 1
  !> The entropy K = P / n^Gamma (as PHANTOM's GR, Liptai & Price 2019), changed
  !> only by dissipation: every S_i with K >= 0 is a state, so cold gas on
  !> orbits is not limited by the recoverability of u; energy conserved to
  !> the integrator's error only.
  integer, parameter, public :: ENERGY_VARIABLE_ENTROPY = 2

  !> Velocities in the viscous terms.
  integer, parameter, public :: RECONSTRUCTION_NONE = 0      !< particle velocities
  integer, parameter, public :: RECONSTRUCTION_VAN_LEER = 1  !< limited, to the pair midpoint

  !> Equations of motion and evolved variables.
  integer, parameter, public :: PHYSICS_NEWTONIAN = 1             !< v, u (sph_hydro)
  integer, parameter, public :: PHYSICS_SPECIAL_RELATIVISTIC = 2  !< S, epsilon (sph_sr_hydro)
  !> S_i, epsilon on a fixed metric (sph_metric; the SR step with its source terms)
  integer, parameter, public :: PHYSICS_GENERAL_RELATIVISTIC = 3

  !> Self-gravity (sph_gravity_tree).
  integer, parameter, public :: SELF_GRAVITY_NONE = 0
  integer, parameter, public :: SELF_GRAVITY_TREE = 1   !< fast multipole tree

  !> Softening of self-gravity and of point masses acting on gas.
  !> Kernel: the potential of each particle's own kernel with its h (Price &
  !> Monaghan 2007), with their correction terms; fixed: the same kernel
  !> shape with one softening_length for every particle.
  integer, parameter, public :: SOFTENING_KERNEL = 1
  integer, parameter, public :: SOFTENING_FIXED = 2

  !> External potential (sph_potentials), centred at potential_centre.
  integer, parameter, public :: POTENTIAL_NONE = 0
  integer, parameter, public :: POTENTIAL_POINT_MASS = 1        !< -G M / r
  integer, parameter, public :: POTENTIAL_PACZYNSKI_WIITA = 2   !< -G M / (r - r_s)

  !> Boundary type of each axis.
  integer, parameter, public :: BOUNDARY_OPEN = 0
  integer, parameter, public :: BOUNDARY_PERIODIC = 1
  integer, parameter, public :: BOUNDARY_MIRROR = 2

  type, public :: sph_options_t
    integer :: ndim = 3
    integer :: kernel = 1
    real(dp) :: eta = 1.2_dp                 !< h = eta (m/rho)^(1/D)
    real(dp) :: h_tolerance = 1.0e-8_dp      !< relative tolerance of the h-rho iteration
    integer :: h_max_iterations = 100
    real(dp) :: gamma = 5.0_dp/3.0_dp        !< adiabatic index of the ideal gas
    integer :: formulation = FORM_VARIATIONAL
    real(dp) :: alpha_min = 0.1_dp           !< floor of steered alpha
    real(dp) :: alpha_max = 1.0_dp           !< ceiling of steered alpha / constant alpha
    real(dp) :: beta = 2.0_dp
    integer :: av_switch = AV_SWITCH_NONE
    real(dp) :: av_decay = 0.1_dp            !< decay time tau = h / (av_decay * v_sig)
    real(dp) :: alpha_u = 1.0_dp             !< conductivity coefficient (ceiling when steered)
    integer :: cond_switch = COND_SWITCH_NONE
    integer :: cond_signal = COND_SIGNAL_PRICE
    real(dp) :: courant = 0.3_dp
    real(dp) :: force_factor = 0.25_dp
    real(dp) :: dt_min = 1.0e-12_dp          !< a step below this is a collapse
    integer :: boundary(3) = BOUNDARY_OPEN
    real(dp) :: lower(3) = 0.0_dp
    real(dp) :: upper(3) = 1.0_dp
    real(dp) :: gravity(3) = 0.0_dp          !< uniform external acceleration
    integer :: gradient = GRADIENT_KERNEL
    integer :: volume = VOLUME_MASS
    real(dp) :: volume_exponent = 0.05_dp    !< k in X = P^k
    integer :: reconstruction = RECONSTRUCTION_NONE
    integer :: physics = PHYSICS_NEWTONIAN
    integer :: sr_dissipation = SR_DISSIPATION_PRESSURE
    integer :: energy_variable = ENERGY_VARIABLE_ENERGY
    ! Gravity beyond the uniform `gravity` above.
    integer :: self_gravity = SELF_GRAVITY_NONE
    real(dp) :: gravitational_constant = 1.0_dp      !< G
    real(dp) :: opening_angle = 0.5_dp               !< theta of the tree, in [0, 1)
    integer :: softening = SOFTENING_KERNEL
    real(dp) :: softening_length = 0.0_dp            !< h of the fixed softening
    !> Free-fall criterion dt <= free_fall_factor sqrt(1 / (G rho)) (self-gravity).
    real(dp) :: free_fall_factor = 0.1_dp
    !> Point-mass orbits: dt <= orbit_factor sqrt(r^3 / (G (M_1 + M_2))); the
    !> same about the hole for GR test particles.
    real(dp) :: orbit_factor = 0.02_dp
    integer :: external_potential = POTENTIAL_NONE
    real(dp) :: potential_mass = 1.0_dp              !< M of the external potential
    real(dp) :: potential_centre(3) = 0.0_dp
    real(dp) :: schwarzschild_radius = 0.0_dp        !< r_s of Paczynski-Wiita
    !> Least work per thread of a step, in neighbour pairs (gas particles times
    !> the neighbours eta implies): smaller steps use fewer threads, since their
    !> parallel regions are too short to share (0: always every thread).
    real(dp) :: pairs_per_thread = 1.0e4_dp
    !> General-relativistic runs: the background (sph_metric's METRIC_*), the
    !> hole's mass M and dimensionless spin a / M (Kerr only), and whether the
    !> particles are test particles (dust on geodesics: no pressure, no
    !> neighbours) rather than gas.
    integer :: metric = METRIC_MINKOWSKI
    real(dp) :: black_hole_mass = 1.0_dp
    real(dp) :: black_hole_spin = 0.0_dp
    logical :: test_particles = .false.
    !> metric = moving-frame: the frame's velocity V (|V| < 1).
    real(dp) :: frame_velocity(3) = 0.0_dp
    !> GR gas: a particle whose (spheroidal) radius falls below this after a
    !> step's drift leaves the run there (0: none); see sph_sr_step.
    real(dp) :: accretion_radius = 0.0_dp
  end type sph_options_t

  public :: validate_options, uses_cullen_dehnen, implied_neighbours


contains

  !> Check every option; on failure name the option and its value.
  subroutine validate_options(opt, status, message)
    type(sph_options_t), intent(in) :: opt
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: axis
    character(len=32) :: value

    status = SPH_OK
    message = ''
    if (opt%ndim < 1 .or. opt%ndim > 3) then
      write (value, '(i0)') opt%ndim
      call set_error(status, message, SPH_ERR_INPUT, &
                     'ndim must be 1, 2 or 3, got '//trim(value))
    else if (.not. kernel_is_valid(opt%kernel)) then
      write (value, '(i0)') opt%kernel
      call set_error(status, message, SPH_ERR_INPUT, 'unknown kernel id '//trim(value))
    else if (.not. positive(opt%eta)) then
      call bad_real('eta', opt%eta)
    else if (implied_neighbours(opt) > MAX_NEIGHBOURS) then
      write (value, '(es10.3)') implied_neighbours(opt)
      call set_error(status, message, SPH_ERR_INPUT, 'eta too large: it implies about ' &
                     //trim(adjustl(value))//' neighbours per particle, more than the ' &
                     //'1000 allowed')
    else if (.not. (non_negative(opt%pairs_per_thread) .and. &
                    ieee_is_finite(opt%pairs_per_thread))) then
      write (value, '(es12.4)') opt%pairs_per_thread
      call set_error(status, message, SPH_ERR_INPUT, &
                     'pairs_per_thread must be finite and >= 0, got '//trim(adjustl(value)))
    else if (.not. positive(opt%h_tolerance)) then
      call bad_real('h_tolerance', opt%h_tolerance)
    else if (opt%h_max_iterations < 1) then
      call set_error(status, message, SPH_ERR_INPUT, 'h_max_iterations must be >= 1')
    else if (.not. (ieee_is_finite(opt%gamma) .and. opt%gamma > 1.0_dp)) then
      write (value, '(es12.4)') opt%gamma
      call set_error(status, message, SPH_ERR_INPUT, &
                     'gamma must be > 1, got '//trim(adjustl(value)))
    else if (opt%formulation /= FORM_VARIATIONAL .and. opt%formulation /= FORM_VANILLA) then
      call set_error(status, message, SPH_ERR_INPUT, 'unknown formulation id')
    else if (.not. (non_negative(opt%alpha_min) .and. non_negative(opt%alpha_max) &
                    .and. opt%alpha_min <= opt%alpha_max)) then
      call set_error(status, message, SPH_ERR_INPUT, &
                     'need 0 <= alpha_min <= alpha_max')
    else if (.not. non_negative(opt%beta)) then
      call bad_real('beta', opt%beta)
    else if (opt%av_switch < AV_SWITCH_NONE .or. opt%av_switch > AV_SWITCH_ROSSWOG2020) then
      call set_error(status, message, SPH_ERR_INPUT, 'unknown viscosity switch id')
    else if (.not. positive(opt%av_decay)) then
      call bad_real('av_decay', opt%av_decay)
    else if (.not. non_negative(opt%alpha_u)) then
      call bad_real('alpha_u', opt%alpha_u)
    else if (opt%cond_switch < COND_SWITCH_NONE .or. opt%cond_switch > COND_SWITCH_PRICE) then
      call set_error(status, message, SPH_ERR_INPUT, 'unknown conductivity switch id')
    else if (opt%cond_signal < COND_SIGNAL_PRICE .or. opt%cond_signal > COND_SIGNAL_APPROACH_LINEAR) then
      call set_error(status, message, SPH_ERR_INPUT, 'unknown conductivity signal speed id')
    else if (.not. (positive(opt%courant) .and. opt%courant <= 1.0_dp)) then
      call bad_real('courant', opt%courant)
    else if (.not. positive(opt%force_factor)) then
      call bad_real('force_factor', opt%force_factor)
    else if (.not. positive(opt%dt_min)) then
      call bad_real('dt_min', opt%dt_min)
    else if (opt%gradient /= GRADIENT_KERNEL .and. opt%gradient /= GRADIENT_MATRIX) then
      call set_error(status, message, SPH_ERR_INPUT, 'unknown gradient id')
    else if (opt%volume /= VOLUME_MASS .and. opt%volume /= VOLUME_PRESSURE) then
      call set_error(status, message, SPH_ERR_INPUT, 'unknown volume element id')
    else if (.not. positive(opt%volume_exponent)) then
      call bad_real('volume_exponent', opt%volume_exponent)
    else if (opt%reconstruction /= RECONSTRUCTION_NONE .and. &
             opt%reconstruction /= RECONSTRUCTION_VAN_LEER) then
      call set_error(status, message, SPH_ERR_INPUT, 'unknown reconstruction id')
    else if (opt%formulation == FORM_VANILLA .and. &
             (opt%gradient /= GRADIENT_KERNEL .or. opt%volume /= VOLUME_MASS .or. &
              opt%reconstruction /= RECONSTRUCTION_NONE)) then
      call set_error(status, message, SPH_ERR_INPUT, 'matrix gradients, pressure volumes '// &
                     'and reconstruction need the variational formulation')
    else if (opt%physics < PHYSICS_NEWTONIAN .or. &
             opt%physics > PHYSICS_GENERAL_RELATIVISTIC) then
      call set_error(status, message, SPH_ERR_INPUT, 'unknown physics id')
    else if (opt%sr_dissipation /= SR_DISSIPATION_PRESSURE .and. &
             opt%sr_dissipation /= SR_DISSIPATION_JUMP) then
      call set_error(status, message, SPH_ERR_INPUT, 'unknown sr_dissipation id')
    else if (opt%physics == PHYSICS_NEWTONIAN .and. &
             opt%sr_dissipation /= SR_DISSIPATION_PRESSURE) then
      call set_error(status, message, SPH_ERR_INPUT, &
                     'sr_dissipation = jump needs relativistic physics')
    else if (opt%energy_variable /= ENERGY_VARIABLE_ENERGY .and. &
             opt%energy_variable /= ENERGY_VARIABLE_ENTROPY) then
      call set_error(status, message, SPH_ERR_INPUT, 'unknown energy_variable id')
    else if (opt%energy_variable == ENERGY_VARIABLE_ENTROPY .and. &
             opt%physics /= PHYSICS_GENERAL_RELATIVISTIC) then
      call set_error(status, message, SPH_ERR_INPUT, &
                     'energy_variable = entropy needs physics = general-relativistic')
    else if (opt%energy_variable == ENERGY_VARIABLE_ENTROPY .and. opt%test_particles) then
      call set_error(status, message, SPH_ERR_INPUT, &
                     'energy_variable = entropy is for gas (test particles are dust)')
    else if (opt%physics /= PHYSICS_NEWTONIAN .and. &
             opt%cond_signal /= COND_SIGNAL_PRICE) then
      call set_error(status, message, SPH_ERR_INPUT, &
                     'cond_signal = linear, velocity or approach-linear needs physics = newtonian')
    else if (opt%physics /= PHYSICS_NEWTONIAN) then
      call check_relativistic()
    end if
    if (status /= SPH_OK) return
    call check_metric()
    if (status /= SPH_OK) return
    if (.not. all(ieee_is_finite(opt%gravity))) then
      call set_error(status, message, SPH_ERR_INPUT, 'gravity must be finite')
      return
    end if
    call check_gravity()
    if (status /= SPH_OK) return

    do axis = 1, opt%ndim
      if (opt%boundary(axis) < BOUNDARY_OPEN .or. opt%boundary(axis) > BOUNDARY_MIRROR) then
        write (value, '(i0)') axis
        call set_error(status, message, SPH_ERR_INPUT, &
                       'unknown boundary type on axis '//trim(value))
        return
      end if
      if (opt%boundary(axis) /= BOUNDARY_OPEN) then
        if (.not. (ieee_is_finite(opt%lower(axis)) .and. ieee_is_finite(opt%upper(axis)) &
                   .and. opt%upper(axis) > opt%lower(axis))) then
          write (value, '(i0)') axis
          call set_error(status, message, SPH_ERR_INPUT, &
                         'box bounds on axis '//trim(value)//' need lower < upper')
          return
        end if
      end if
    end do

  contains

    !> The background metric of general-relativistic runs.
    subroutine check_metric()
      if (opt%metric < METRIC_MINKOWSKI .or. opt%metric > METRIC_MOVING_FRAME) then
        call set_error(status, message, SPH_ERR_INPUT, 'unknown metric id')
      else if (.not. (all(ieee_is_finite(opt%frame_velocity)) .and. &
                      norm2(opt%frame_velocity) < 1.0_dp)) then
        call set_error(status, message, SPH_ERR_INPUT, 'frame_velocity must have |V| < 1')
      else if (opt%metric /= METRIC_MOVING_FRAME .and. any(opt%frame_velocity /= 0.0_dp)) then
        call set_error(status, message, SPH_ERR_INPUT, 'frame_velocity needs metric = moving-frame')
      else if (opt%physics /= PHYSICS_GENERAL_RELATIVISTIC .and. &
               (opt%metric /= METRIC_MINKOWSKI .or. opt%test_particles)) then
        call set_error(status, message, SPH_ERR_INPUT, &
                       'metric and test_particles need physics = general-relativistic')
      else if (.not. (ieee_is_finite(opt%accretion_radius) .and. &
                      opt%accretion_radius >= 0.0_dp)) then
        call set_error(status, message, SPH_ERR_INPUT, 'accretion_radius must be >= 0')
      else if (opt%accretion_radius > 0.0_dp .and. &
               opt%physics /= PHYSICS_GENERAL_RELATIVISTIC) then
        call set_error(status, message, SPH_ERR_INPUT, &
                       'accretion_radius needs physics = general-relativistic')
      else if (opt%metric == METRIC_MINKOWSKI .or. opt%metric == METRIC_MOVING_FRAME) then
        return
      else if (opt%ndim /= 3) then
        call set_error(status, message, SPH_ERR_INPUT, &
                       'a curved metric (schwarzschild, kerr) needs ndim = 3')
      else if (.not. positive(opt%black_hole_mass)) then
        call bad_real('black_hole_mass', opt%black_hole_mass)
      else if (.not. (ieee_is_finite(opt%black_hole_spin) .and. &
                      abs(opt%black_hole_spin) <= 1.0_dp)) then
        write (value, '(es12.4)') opt%black_hole_spin
        call set_error(status, message, SPH_ERR_INPUT, &
                       'black_hole_spin (a / M) must be in [-1, 1], got '//trim(adjustl(value)))
      else if (opt%metric == METRIC_SCHWARZSCHILD .and. opt%black_hole_spin /= 0.0_dp) then
        call set_error(status, message, SPH_ERR_INPUT, &
                       'metric = schwarzschild has no spin (use metric = kerr)')
      else if (any(opt%boundary /= BOUNDARY_OPEN)) then
        call set_error(status, message, SPH_ERR_INPUT, &
                       'a curved metric needs open boundaries')
      end if
    end subroutine check_metric

    !> Self-gravity, softening, the time-step factors of gravity and the
    !> external potential.
    subroutine check_gravity()
      integer :: axis
      if (opt%self_gravity /= SELF_GRAVITY_NONE .and. opt%self_gravity /= SELF_GRAVITY_TREE) then
        call set_error(status, message, SPH_ERR_INPUT, 'unknown self_gravity id')
      else if (.not. positive(opt%gravitational_constant)) then
        call bad_real('gravitational_constant', opt%gravitational_constant)
      else if (.not. (ieee_is_finite(opt%opening_angle) .and. opt%opening_angle >= 0.0_dp &
                      .and. opt%opening_angle < 1.0_dp)) then
        write (value, '(es12.4)') opt%opening_angle
        call set_error(status, message, SPH_ERR_INPUT, &
                       'opening_angle must be in [0, 1), got '//trim(adjustl(value)))
      else if (opt%softening /= SOFTENING_KERNEL .and. opt%softening /= SOFTENING_FIXED) then
        call set_error(status, message, SPH_ERR_INPUT, 'unknown softening id')
      else if (.not. non_negative(opt%softening_length)) then
        write (value, '(es12.4)') opt%softening_length
        call set_error(status, message, SPH_ERR_INPUT, &
                       'softening_length must be >= 0, got '//trim(adjustl(value)))
      else if (opt%softening == SOFTENING_FIXED .and. .not. opt%softening_length > 0.0_dp) then
        call set_error(status, message, SPH_ERR_INPUT, &
                       'softening = fixed needs softening_length > 0')
      else if (.not. positive(opt%free_fall_factor)) then
        call bad_real('free_fall_factor', opt%free_fall_factor)
      else if (.not. positive(opt%orbit_factor)) then
        call bad_real('orbit_factor', opt%orbit_factor)
      else if (opt%external_potential < POTENTIAL_NONE .or. &
               opt%external_potential > POTENTIAL_PACZYNSKI_WIITA) then
        call set_error(status, message, SPH_ERR_INPUT, 'unknown external_potential id')
      else if (.not. positive(opt%potential_mass)) then
        call bad_real('potential_mass', opt%potential_mass)
      else if (.not. all(ieee_is_finite(opt%potential_centre))) then
        call set_error(status, message, SPH_ERR_INPUT, 'potential_centre must be finite')
      else if (.not. non_negative(opt%schwarzschild_radius)) then
        write (value, '(es12.4)') opt%schwarzschild_radius
        call set_error(status, message, SPH_ERR_INPUT, &
                       'schwarzschild_radius must be >= 0, got '//trim(adjustl(value)))
      else if (opt%external_potential == POTENTIAL_PACZYNSKI_WIITA .and. &
               .not. opt%schwarzschild_radius > 0.0_dp) then
        call set_error(status, message, SPH_ERR_INPUT, &
                       'external_potential = paczynski-wiita needs schwarzschild_radius > 0')
      end if
      if (status /= SPH_OK .or. opt%self_gravity == SELF_GRAVITY_NONE) return
      ! The tree sums over all particles in open space, in three dimensions.
      if (opt%ndim /= 3) then
        call set_error(status, message, SPH_ERR_INPUT, 'self_gravity needs ndim = 3')
        return
      end if
      do axis = 1, 3
        if (opt%boundary(axis) /= BOUNDARY_OPEN) then
          call set_error(status, message, SPH_ERR_INPUT, 'self_gravity needs open '// &
                         'boundaries (no periodic images or mirror walls)')
          return
        end if
      end do
      if (opt%softening == SOFTENING_KERNEL .and. opt%volume /= VOLUME_MASS) then
        ! Price & Monaghan's terms follow from h(rho); with X = P^k h follows kappa.
        call set_error(status, message, SPH_ERR_INPUT, 'self_gravity with softening = '// &
                       'kernel needs volume = mass (or softening = fixed)')
      end if
    end subroutine check_gravity

    !> The relativistic core has the variational equations with kernel
    !> gradients, m/rho-type volumes and no external gravity; every switch
    !> (sph_sr_hydro returns what Cullen & Dehnen's and Price's need).
    subroutine check_relativistic()
      if (opt%gamma > 2.0_dp) then
        ! c_s^2 = Gamma P / (n w) < 1 for every state needs Gamma <= 2.
        call set_error(status, message, SPH_ERR_INPUT, &
                       'relativistic physics needs gamma <= 2 (causal sound speed)')
      else if (opt%formulation /= FORM_VARIATIONAL) then
        call set_error(status, message, SPH_ERR_INPUT, &
                       'relativistic physics needs formulation = variational')
      else if (opt%gradient /= GRADIENT_KERNEL) then
        call set_error(status, message, SPH_ERR_INPUT, &
                       'relativistic physics does not support matrix gradients')
      else if (opt%volume /= VOLUME_MASS) then
        call set_error(status, message, SPH_ERR_INPUT, &
                       'relativistic physics does not support pressure volumes')
      else if (opt%reconstruction /= RECONSTRUCTION_NONE) then
        call set_error(status, message, SPH_ERR_INPUT, &
                       'relativistic physics does not support reconstruction')
      else if (any(opt%gravity /= 0.0_dp) .or. opt%self_gravity /= SELF_GRAVITY_NONE .or. &
               opt%external_potential /= POTENTIAL_NONE) then
        call set_error(status, message, SPH_ERR_INPUT, &
                       'relativistic physics does not support Newtonian gravity (a '// &
                       'general-relativistic run has its metric)')
      else if (opt%av_switch == AV_SWITCH_ENTROPY .or. opt%av_switch == AV_SWITCH_ENTROPY_NOISE &
               .or. opt%av_switch == AV_SWITCH_ROSSWOG2020) then
        call set_error(status, message, SPH_ERR_INPUT, 'relativistic physics '// &
                       'does not support the viscosity switches entropy, entropy-noise and '// &
                       'rosswog2020')
      end if
    end subroutine check_relativistic

    subroutine bad_real(name, x)
      character(len=*), intent(in) :: name
      real(dp), intent(in) :: x
      write (value, '(es12.4)') x
      call set_error(status, message, SPH_ERR_INPUT, &
                     trim(name)//' must be positive, got '//trim(adjustl(value)))
    end subroutine bad_real

  end subroutine validate_options

  !> Neighbours within the kernel support of a particle on a uniform lattice:
  !> the volume of the unit ball in ndim dimensions times (support eta)^ndim.
  pure real(dp) function implied_neighbours(opt)
    type(sph_options_t), intent(in) :: opt
    real(dp), parameter :: unit_ball(3) = [2.0_dp, acos(-1.0_dp), 4.0_dp / 3.0_dp * acos(-1.0_dp)]
    implied_neighbours = unit_ball(opt%ndim) * (kernel_support(opt%kernel) * opt%eta)**opt%ndim
  end function implied_neighbours

  !> Whether the viscosity switch uses the Cullen & Dehnen (2010) shock
  !> indicator (and so needs the shear and the divergence-sign ratio R).
  pure logical function uses_cullen_dehnen(opt)
    type(sph_options_t), intent(in) :: opt
    uses_cullen_dehnen = opt%av_switch == AV_SWITCH_CULLEN_DEHNEN .or. &
                         opt%av_switch == AV_SWITCH_ENTROPY .or. &
                         opt%av_switch == AV_SWITCH_ENTROPY_NOISE
  end function uses_cullen_dehnen

  pure logical function positive(x)
    real(dp), intent(in) :: x
    positive = ieee_is_finite(x) .and. x > 0.0_dp
  end function positive

  pure logical function non_negative(x)
    real(dp), intent(in) :: x
    non_negative = ieee_is_finite(x) .and. x >= 0.0_dp
  end function non_negative
end module sph_config
