!> Gravity of point masses: a fixed external potential and sink particles.
!>
!> * External potentials centred at opt%potential_centre, of mass M:
!>   a point mass, Phi = -G M / r, and the pseudo-Newtonian potential of
!>   Paczynski & Wiita (1980, A&A 88, 23), Phi = -G M / (r - r_s), r_s the
!>   Schwarzschild radius, which reproduces the innermost stable circular
!>   orbit at 3 r_s and the marginally bound orbit at 2 r_s of a
!>   Schwarzschild black hole.
!> * Sinks (Bate, Bonnell & Price 1995, MNRAS 277, 362): point masses with
!>   their own arrays that feel and exert gravity.  A sink acts on gas and
!>   on other sinks through the kernel-softened potential of its softening
!>   length eps (Newtonian for eps = 0 and beyond the kernel's support);
!>   between two sinks the two potentials are averaged, so that every pair
!>   force is antisymmetric and momentum is conserved.  Gas inside a sink's
!>   accretion radius that is bound to it (and more bound to it than to any
!>   other sink) is accreted: its mass and momentum are added to the sink,
!>   which moves to the common centre of mass, and the pair's orbital
!>   angular momentum goes into the sink's spin, so that mass, momentum and
!>   angular momentum are conserved exactly.
!>
!> Sums over the gas (its pull on the sinks, its potential energy, what it
!> gives the sinks it joins) are exact (sph_exact_sum), so the results are
!> the same bits for any thread count, any order of the particles in memory
!> and any sharing of the gas between MPI processes (the caller adds the
!> processes' sums).  No state is kept in the module.
module sph_point_masses
  use sph_kinds, only: dp
  use sph_errors, only: SPH_OK, SPH_ERR_STATE, set_error
  use sph_exact_sum, only: exact_sum_t, exact_add, exact_merge, exact_value
  use sph_config, only: sph_options_t, POTENTIAL_NONE, POTENTIAL_POINT_MASS, &
                        POTENTIAL_PACZYNSKI_WIITA
  use sph_softening, only: softened_shapes
  use sph_kernels, only: kernel_support
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  implicit none
  private

  !> Sink particles as seen by the integrator (all arrays belong to the caller).
  type, public :: sink_state_t
    integer :: n = 0
    real(dp), pointer, contiguous :: x(:, :) => null(), v(:, :) => null(), acc(:, :) => null()
    real(dp), pointer, contiguous :: spin(:, :) => null()          !< (3, n) angular momentum
    !> (3, n) couple left by the last accretions, added to the spin at the
    !> next first kick (see accrete)
    real(dp), pointer, contiguous :: torque(:, :) => null()
    real(dp), pointer, contiguous :: mass(:) => null(), radius(:) => null()
    real(dp), pointer, contiguous :: softening(:) => null(), potential(:) => null()
  end type sink_state_t

  public :: external_field, has_point_masses, point_mass_gravity, sink_gravity, &
            point_mass_time_step
  public :: check_sinks, accretion_targets, accretion_spin, merge_accreted


contains

  !> Whether the options or the sinks put any point mass in the run.
  pure logical function has_point_masses(opt, sinks)
    type(sph_options_t), intent(in) :: opt
    type(sink_state_t), intent(in) :: sinks
    has_point_masses = opt%external_potential /= POTENTIAL_NONE .or. sinks%n > 0
  end function has_point_masses

  !> Acceleration and potential per unit mass of the external potential at x.
  pure subroutine external_field(opt, x, acc, phi)
    type(sph_options_t), intent(in) :: opt
    real(dp), intent(in) :: x(:)
    real(dp), intent(out) :: acc(:), phi
    real(dp) :: d(3), r, gm, slope
    integer :: nd
    nd = size(x)
    acc(1:nd) = 0.0_dp
    phi = 0.0_dp
    if (opt%external_potential == POTENTIAL_NONE) return
    d = 0.0_dp
    d(1:nd) = x(1:nd) - opt%potential_centre(1:nd)
    r = norm2(d(1:nd))
    gm = opt%gravitational_constant*opt%potential_mass
    select case (opt%external_potential)
    case (POTENTIAL_POINT_MASS)
      phi = -gm/r
      slope = gm/r**2
    case (POTENTIAL_PACZYNSKI_WIITA)
      ! d Phi / d r = G M / (r - r_s)^2 (Paczynski & Wiita 1980).
      phi = -gm/(r - opt%schwarzschild_radius)
      slope = gm/(r - opt%schwarzschild_radius)**2
    case default
      slope = 0.0_dp
    end select
    acc(1:nd) = -slope*d(1:nd)/r
  end subroutine external_field

  !> Sink positions must not lie inside the accretion radius of another sink,
  !> within the horizon of a Paczynski-Wiita potential, or on its centre.
  subroutine check_sinks(opt, sinks, status, message)
    type(sph_options_t), intent(in) :: opt
    type(sink_state_t), intent(in) :: sinks
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: i, j, nd
    character(len=120) :: text
    status = SPH_OK
    message = ''
    nd = opt%ndim
    do i = 1, sinks%n
      if (.not. (all(ieee_is_finite(sinks%x(1:nd, i))) .and. &
                 all(ieee_is_finite(sinks%v(1:nd, i))))) then
        write (text, '(a,i0,a)') 'sink ', i, ': position or velocity is not finite'
      else if (.not. (ieee_is_finite(sinks%mass(i)) .and. sinks%mass(i) > 0.0_dp)) then
        write (text, '(a,i0,a)') 'sink ', i, ': mass must be positive and finite'
      else if (.not. (ieee_is_finite(sinks%radius(i)) .and. sinks%radius(i) >= 0.0_dp)) then
        write (text, '(a,i0,a)') 'sink ', i, ': accretion radius must be >= 0 and finite'
      else if (.not. (ieee_is_finite(sinks%softening(i)) .and. sinks%softening(i) >= 0.0_dp)) then
        write (text, '(a,i0,a)') 'sink ', i, ': softening length must be >= 0 and finite'
      else
        text = ''
        do j = 1, sinks%n
          if (j == i) cycle
          if (norm2(sinks%x(1:nd, i) - sinks%x(1:nd, j)) <= max(sinks%radius(i), &
                                                                sinks%radius(j))) then
            write (text, '(a,i0,a,i0)') 'sink ', i, ' lies inside the accretion radius of sink ', j
            if (sinks%radius(i) > sinks%radius(j)) &
              write (text, '(a,i0,a,i0)') 'sink ', j, &
                ' lies inside the accretion radius of sink ', i
            exit
          end if
        end do
        if (len_trim(text) == 0 .and. opt%external_potential == POTENTIAL_PACZYNSKI_WIITA) then
          if (norm2(sinks%x(1:nd, i) - opt%potential_centre(1:nd)) <= &
              opt%schwarzschild_radius) &
            write (text, '(a,i0,a)') 'sink ', i, &
              ' lies within the Schwarzschild radius of the external potential'
        end if
      end if
      if (len_trim(text) > 0) then
        call set_error(status, message, SPH_ERR_STATE, trim(text))
        return
      end if
    end do
  end subroutine check_sinks

  !> Add the gravity of the external potential and of the sinks to the gas
  !> accelerations (of particles that move) and potentials; only particles
  !> a <= active take part (the others are copies of another process's).
  !> The gas's potential energy in them, sum m (Phi_ext + Phi_sinks), is
  !> added to `energy`, and per sink the gas's pull and potential there,
  !> sum_a m_a radial (x_a - x_i) (1:3) and sum_a m_a Phi_ai (4), to `pull`
  !> (exact sums: the same for any order, thread count or sharing of the gas
  !> between processes).  sink_gravity then completes the sinks.
  subroutine point_mass_gravity(opt, n, active, x, mass, frozen, acc, potential, sinks, &
                                energy, pull)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: n, active
    real(dp), intent(in) :: x(:, :), mass(:)
    integer, intent(in) :: frozen(:)
    real(dp), intent(inout) :: acc(:, :), potential(:)
    type(sink_state_t), intent(in) :: sinks
    type(exact_sum_t), intent(inout) :: energy
    type(exact_sum_t), intent(inout) :: pull(4, sinks%n)
    type(exact_sum_t) :: thread_energy
    type(exact_sum_t), allocatable :: thread_pull(:, :)
    real(dp) :: g(3), phi, ge(3), phe, d(3), radial, pair_phi
    integer :: nd, a, i, k, ns
    nd = opt%ndim
    ns = sinks%n
    !$omp parallel default(shared) private(a, i, k, g, phi, ge, phe, d, radial, pair_phi, &
    !$omp thread_energy, thread_pull)
    thread_energy = exact_sum_t()
    allocate (thread_pull(4, ns))
    !$omp do schedule(static)
    do a = 1, min(n, active)
      g = 0.0_dp
      call external_field(opt, x(1:nd, a), ge(1:nd), phe)
      g(1:nd) = ge(1:nd)
      phi = phe
      do i = 1, ns
        d = 0.0_dp
        d(1:nd) = x(1:nd, a) - sinks%x(1:nd, i)
        call sink_pair(opt, norm2(d), sinks%softening(i), sinks%softening(i), radial, pair_phi)
        ! On the gas particle towards the sink, and the reaction on the sink.
        g = g - sinks%mass(i)*radial*d
        phi = phi + sinks%mass(i)*pair_phi
        do k = 1, 3
          call exact_add(thread_pull(k, i), mass(a)*radial*d(k))
        end do
        call exact_add(thread_pull(4, i), mass(a)*pair_phi)
      end do
      potential(a) = potential(a) + phi
      call exact_add(thread_energy, mass(a)*phi)
      if (frozen(a) == 0) acc(1:nd, a) = acc(1:nd, a) + g(1:nd)
    end do
    !$omp end do
    ! Exact sums merge in any order.
    !$omp critical (point_mass_sums)
    call exact_merge(energy, thread_energy)
    do i = 1, ns
      do k = 1, 4
        call exact_merge(pull(k, i), thread_pull(k, i))
      end do
    end do
    !$omp end critical (point_mass_sums)
    !$omp end parallel
  end subroutine point_mass_gravity

  !> The sinks' accelerations and potentials: the gas's pull (`pull`, summed
  !> over all the gas), the other sinks and the external potential; returns
  !> sum_sinks M (Phi_ext + Phi_other sinks / 2), their part of the
  !> potential energy.
  subroutine sink_gravity(opt, sinks, pull, sink_energy)
    type(sph_options_t), intent(in) :: opt
    type(sink_state_t), intent(inout) :: sinks
    type(exact_sum_t), intent(in) :: pull(4, sinks%n)
    real(dp), intent(out) :: sink_energy
    real(dp) :: g(3), phi, ge(3), phe, d(3), radial, pair_phi
    integer :: nd, i, j, k
    nd = opt%ndim
    sink_energy = 0.0_dp
    do i = 1, sinks%n
      do k = 1, 3
        g(k) = exact_value(pull(k, i))
      end do
      phi = exact_value(pull(4, i))
      call external_field(opt, sinks%x(1:nd, i), ge(1:nd), phe)
      g(1:nd) = g(1:nd) + ge(1:nd)
      phi = phi + phe
      sink_energy = sink_energy + sinks%mass(i)*phe
      do j = 1, sinks%n
        if (j == i) cycle
        d = 0.0_dp
        d(1:nd) = sinks%x(1:nd, i) - sinks%x(1:nd, j)
        call sink_pair(opt, norm2(d), sinks%softening(i), sinks%softening(j), radial, pair_phi)
        g = g - sinks%mass(j)*radial*d
        phi = phi + sinks%mass(j)*pair_phi
        sink_energy = sink_energy + 0.5_dp*sinks%mass(i)*sinks%mass(j)*pair_phi
      end do
      sinks%acc(1:nd, i) = g(1:nd)
      sinks%potential(i) = phi
    end do
  end subroutine sink_gravity

  !> The pair terms of a sink interaction per unit G and source mass at
  !> separation r: radial = (phi'(r, eps_1) + phi'(r, eps_2)) / (2 r) (so the
  !> acceleration is -M radial (x - x_source)) and the pair potential, with
  !> the kernel-softened potential of the softening lengths (Newtonian for
  !> eps = 0), multiplied by G.
  pure subroutine sink_pair(opt, r, eps_1, eps_2, radial, phi)
    type(sph_options_t), intent(in) :: opt
    real(dp), intent(in) :: r, eps_1, eps_2
    real(dp), intent(out) :: radial, phi
    real(dp) :: phi_1, phi_2, f_1, f_2
    call softened_pair(opt%kernel, r, eps_1, phi_1, f_1)
    call softened_pair(opt%kernel, r, eps_2, phi_2, f_2)
    radial = 0.0_dp
    if (r > 0.0_dp) radial = opt%gravitational_constant*0.5_dp*(f_1 + f_2)/r
    phi = opt%gravitational_constant*0.5_dp*(phi_1 + phi_2)
  end subroutine sink_pair

  !> phi(r, eps) and d phi / dr per unit source mass (G = 1).
  pure subroutine softened_pair(kernel, r, eps, phi, force)
    integer, intent(in) :: kernel
    real(dp), intent(in) :: r, eps
    real(dp), intent(out) :: phi, force
    real(dp) :: shape_phi, shape_force
    if (eps > 0.0_dp) then
      call softened_shapes(kernel, r/eps, shape_phi, shape_force)
      phi = shape_phi/eps
      force = shape_force/eps**2
    else
      phi = -1.0_dp/r
      force = 1.0_dp/r**2
    end if
  end subroutine softened_pair

  !> Time-step limit of the point masses: each sink on its orbit about every
  !> other sink and about the centre of the external potential,
  !> dt <= orbit_factor sqrt(r^3 / (G (M_1 + M_2))), r at least the larger
  !> softening reach (the force is bounded inside it).  huge() without sinks.
  pure real(dp) function point_mass_time_step(opt, sinks) result(dt)
    type(sph_options_t), intent(in) :: opt
    type(sink_state_t), intent(in) :: sinks
    real(dp) :: r, reach
    integer :: i, j, nd
    dt = huge(1.0_dp)
    nd = opt%ndim
    do i = 1, sinks%n
      do j = i + 1, sinks%n
        reach = kernel_support(opt%kernel)*max(sinks%softening(i), sinks%softening(j))
        r = max(norm2(sinks%x(1:nd, i) - sinks%x(1:nd, j)), reach)
        if (r > 0.0_dp) dt = min(dt, opt%orbit_factor*sqrt(r**3/(opt%gravitational_constant &
                                                            *(sinks%mass(i) + sinks%mass(j)))))
      end do
      if (opt%external_potential /= POTENTIAL_NONE) then
        r = norm2(sinks%x(1:nd, i) - opt%potential_centre(1:nd))
        if (r > 0.0_dp) dt = min(dt, opt%orbit_factor*sqrt(r**3/(opt%gravitational_constant &
                                                            *(sinks%mass(i) + opt%potential_mass))))
      end if
    end do
  end function point_mass_time_step

  !> Accretion onto sinks (Bate, Bonnell & Price 1995, sec. 2.2): a gas
  !> particle a that moves, lies within the accretion radius of sink i and
  !> is bound to it, e = |v_a - v_i|^2 / 2 + Phi_ai < 0 (Phi_ai the pair
  !> potential), joins the sink to which it is most bound (decided on the
  !> sinks as they are before any accretion).  The sink takes the mass and
  !> momentum of all that join it and moves to their common centre of mass
  !> X; the orbital angular momentum of its parts about X,
  !> sum_parts m (x - X) x (v - V), is added to its spin.  Its acceleration
  !> becomes the parts' centre-of-mass acceleration: until the next
  !> evaluation the forces of the last one act on the merged body as on its
  !> parts, so the total force stays zero and momentum stays conserved
  !> exactly.  Those forces' torque about X, sum_parts (x - X) x m a, is kept
  !> in `torque` and added to the spin with the next half kick, so angular
  !> momentum is conserved exactly too.
  !>
  !> The sums over the accreted particles are exact (sph_exact_sum), so the
  !> result does not depend on the order of the particles or on how they are
  !> shared between MPI processes: accretion_targets chooses and sums the
  !> first moments, accretion_spin the moments about the new centres, and
  !> merge_accreted updates the sinks (the caller adds the sums over the
  !> processes in between).  accreted(a) = sink number, 0 otherwise.
  subroutine accretion_targets(opt, n, x, v, acc, mass, frozen, sinks, accreted, count, first)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :), v(:, :), acc(:, :), mass(:)
    integer, intent(in) :: frozen(:)
    type(sink_state_t), intent(in) :: sinks
    integer, intent(out) :: accreted(:)
    integer, intent(out) :: count
    !> Per sink: sum m, sum m x (3), sum m v (3), sum m a (3) of what joins it.
    type(exact_sum_t), intent(out) :: first(10, sinks%n)
    real(dp) :: d(3), dv(3), r, e, best, radial, pair_phi
    integer :: a, i, target, nd, k
    nd = opt%ndim
    accreted(1:n) = 0
    count = 0
    if (sinks%n == 0) return
    !$omp parallel do schedule(static) private(i, d, dv, r, e, best, target, radial, pair_phi)
    do a = 1, n
      if (frozen(a) /= 0) cycle
      best = 0.0_dp
      target = 0
      do i = 1, sinks%n
        d = 0.0_dp
        dv = 0.0_dp
        d(1:nd) = x(1:nd, a) - sinks%x(1:nd, i)
        r = norm2(d)
        if (r >= sinks%radius(i)) cycle
        dv(1:nd) = v(1:nd, a) - sinks%v(1:nd, i)
        call sink_pair(opt, r, sinks%softening(i), sinks%softening(i), radial, pair_phi)
        e = 0.5_dp*dot_product(dv, dv) + sinks%mass(i)*pair_phi
        if (e < best) then
          best = e
          target = i
        end if
      end do
      accreted(a) = target
    end do
    !$omp end parallel do
    do a = 1, n
      i = accreted(a)
      if (i == 0) cycle
      count = count + 1
      call exact_add(first(1, i), mass(a))
      do k = 1, nd
        call exact_add(first(1 + k, i), mass(a)*x(k, a))
        call exact_add(first(4 + k, i), mass(a)*v(k, a))
        call exact_add(first(7 + k, i), mass(a)*acc(k, a))
      end do
    end do
  end subroutine accretion_targets

  !> The centre of mass X, its velocity V and acceleration of each sink with
  !> what joins it (from the summed first moments), and per sink the sums
  !> over the accreted particles of m (x - X) x (v - V) and (x - X) x m a.
  subroutine accretion_spin(opt, n, x, v, acc, mass, sinks, accreted, first, centre, second)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :), v(:, :), acc(:, :), mass(:)
    type(sink_state_t), intent(in) :: sinks
    integer, intent(in) :: accreted(:)
    type(exact_sum_t), intent(in) :: first(10, sinks%n)
    !> Per sink: new mass, X (3), V (3), acceleration (3) (mass 0: nothing joins it).
    real(dp), intent(out) :: centre(10, sinks%n)
    type(exact_sum_t), intent(out) :: second(6, sinks%n)
    real(dp) :: joined, d(3), dv(3), force(3), sums(10)
    integer :: a, i, nd, k
    nd = opt%ndim
    do i = 1, sinks%n
      centre(:, i) = 0.0_dp
      joined = exact_value(first(1, i))
      if (joined == 0.0_dp) cycle
      do k = 1, 10
        sums(k) = exact_value(first(k, i))
      end do
      centre(1, i) = sinks%mass(i) + joined
      centre(2:1 + nd, i) = (sinks%mass(i)*sinks%x(1:nd, i) + sums(2:1 + nd))/centre(1, i)
      centre(5:4 + nd, i) = (sinks%mass(i)*sinks%v(1:nd, i) + sums(5:4 + nd))/centre(1, i)
      centre(8:7 + nd, i) = (sinks%mass(i)*sinks%acc(1:nd, i) + sums(8:7 + nd))/centre(1, i)
    end do
    do a = 1, n
      i = accreted(a)
      if (i == 0) cycle
      d = 0.0_dp
      dv = 0.0_dp
      force = 0.0_dp
      d(1:nd) = x(1:nd, a) - centre(2:1 + nd, i)
      dv(1:nd) = v(1:nd, a) - centre(5:4 + nd, i)
      force(1:nd) = mass(a)*acc(1:nd, a)
      call add_cross(second(1:3, i), mass(a), d, dv)
      call add_cross(second(4:6, i), 1.0_dp, d, force)
    end do
  end subroutine accretion_spin

  !> The sinks that took particles: mass, position, velocity and acceleration
  !> of the merged body, its parts' orbital angular momentum added to the
  !> spin and their forces' couple to the torque (sums over all processes).
  subroutine merge_accreted(opt, sinks, centre, second)
    type(sph_options_t), intent(in) :: opt
    type(sink_state_t), intent(inout) :: sinks
    real(dp), intent(in) :: centre(10, sinks%n)
    type(exact_sum_t), intent(in) :: second(6, sinks%n)
    type(exact_sum_t) :: own(6)
    real(dp) :: d(3), dv(3), force(3)
    integer :: i, nd, k
    nd = opt%ndim
    do i = 1, sinks%n
      if (centre(1, i) == 0.0_dp) cycle
      own = second(:, i)
      d = 0.0_dp
      dv = 0.0_dp
      force = 0.0_dp
      d(1:nd) = sinks%x(1:nd, i) - centre(2:1 + nd, i)
      dv(1:nd) = sinks%v(1:nd, i) - centre(5:4 + nd, i)
      force(1:nd) = sinks%mass(i)*sinks%acc(1:nd, i)
      call add_cross(own(1:3), sinks%mass(i), d, dv)
      call add_cross(own(4:6), 1.0_dp, d, force)
      do k = 1, 3
        sinks%spin(k, i) = sinks%spin(k, i) + exact_value(own(k))
        sinks%torque(k, i) = sinks%torque(k, i) + exact_value(own(3 + k))
      end do
      sinks%mass(i) = centre(1, i)
      sinks%x(1:nd, i) = centre(2:1 + nd, i)
      sinks%v(1:nd, i) = centre(5:4 + nd, i)
      sinks%acc(1:nd, i) = centre(8:7 + nd, i)
    end do
  end subroutine merge_accreted

  !> total(1:3) += the components of m (a x b), each product exactly.
  subroutine add_cross(total, m, a, b)
    type(exact_sum_t), intent(inout) :: total(3)
    real(dp), intent(in) :: m, a(3), b(3)
    call exact_add(total(1), m*(a(2)*b(3)))
    call exact_add(total(1), -m*(a(3)*b(2)))
    call exact_add(total(2), m*(a(3)*b(1)))
    call exact_add(total(2), -m*(a(1)*b(3)))
    call exact_add(total(3), m*(a(1)*b(2)))
    call exact_add(total(3), -m*(a(2)*b(1)))
  end subroutine add_cross
end module sph_point_masses
