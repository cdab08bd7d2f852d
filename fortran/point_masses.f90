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
!> Sums over gas run in the order the caller gives (the cell order of the
!> neighbour grid, by position), in fixed blocks summed in block order, so
!> the results are the same bits for any thread count and any order of the
!> particles in memory; the gas's potential energy is an exact sum
!> (sph_exact_sum), the same bits however the gas is shared out.  No state
!> is kept in the module.
module sph_point_masses
  use sph_kinds, only: dp
  use sph_errors, only: SPH_OK, SPH_ERR_STATE, set_error
  use sph_exact_sum, only: exact_sum_t, exact_add, exact_merge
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

  public :: external_field, has_point_masses, point_mass_gravity, point_mass_time_step
  public :: check_sinks, accrete

  !> Gas particles per block of the ordered sums (fixed: thread-count independent).
  integer, parameter :: block_size = 2048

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
  !> accelerations (of particles that move) and potentials, and set the
  !> sinks' accelerations and potentials (external potential, gas and other
  !> sinks).  `order(1:n)` is the order of the gas sums; only particles
  !> a <= active take part (the others are copies of another process's).
  !> The potential energy of the point masses is sum_gas m (Phi_ext +
  !> Phi_sinks), added to `gas_energy`, plus `sink_energy` = sum_sinks M
  !> (Phi_ext + Phi_other sinks / 2).
  subroutine point_mass_gravity(opt, n, active, x, mass, frozen, order, acc, potential, sinks, &
                                gas_energy, sink_energy)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: n, active
    real(dp), intent(in) :: x(:, :), mass(:)
    integer, intent(in) :: frozen(:), order(:)
    real(dp), intent(inout) :: acc(:, :), potential(:)
    type(sink_state_t), intent(inout) :: sinks
    type(exact_sum_t), intent(inout) :: gas_energy
    real(dp), intent(out) :: sink_energy
    !> Per block and sink: the gas's pull on the sink (1:3) and its potential there (4).
    real(dp), allocatable :: block_sink(:, :, :)
    type(exact_sum_t) :: thread_energy
    real(dp) :: g(3), phi, ge(3), phe, d(3), radial, pair_phi
    integer :: nd, blocks, block, k, a, i, j, ns, first, last
    nd = opt%ndim
    ns = sinks%n
    blocks = (n + block_size - 1)/block_size
    allocate (block_sink(4, max(ns, 1), blocks))

    ! Gas: external potential and sinks (each particle sums its own terms);
    ! per block, the gas's terms on each sink (summed over the block in order).
    !$omp parallel default(shared) private(first, last, k, a, i, g, phi, ge, phe, d, &
    !$omp radial, pair_phi, thread_energy)
    thread_energy = exact_sum_t()
    !$omp do schedule(static)
    do block = 1, blocks
      first = (block - 1)*block_size + 1
      last = min(block*block_size, n)
      block_sink(:, :, block) = 0.0_dp
      do k = first, last
        a = order(k)
        if (a > active) cycle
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
          block_sink(1:3, i, block) = block_sink(1:3, i, block) + mass(a)*radial*d
          block_sink(4, i, block) = block_sink(4, i, block) + mass(a)*pair_phi
        end do
        potential(a) = potential(a) + phi
        call exact_add(thread_energy, mass(a)*phi)
        if (frozen(a) == 0) acc(1:nd, a) = acc(1:nd, a) + g(1:nd)
      end do
    end do
    !$omp end do
    ! Exact sums merge in any order.
    !$omp critical (point_mass_energy)
    call exact_merge(gas_energy, thread_energy)
    !$omp end critical (point_mass_energy)
    !$omp end parallel

    ! Sinks: the gas's pull, other sinks and the external potential.
    sink_energy = 0.0_dp
    do i = 1, ns
      g = 0.0_dp
      phi = 0.0_dp
      do block = 1, blocks
        g = g + block_sink(1:3, i, block)
        phi = phi + block_sink(4, i, block)
      end do
      call external_field(opt, sinks%x(1:nd, i), ge(1:nd), phe)
      g(1:nd) = g(1:nd) + ge(1:nd)
      phi = phi + phe
      sink_energy = sink_energy + sinks%mass(i)*phe
      do j = 1, ns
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
  end subroutine point_mass_gravity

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
  !> potential), joins the sink to which it is most bound.  The sink takes
  !> its mass and momentum and moves to the common centre of mass; the
  !> pair's orbital angular momentum mu (x_a - x_i) x (v_a - v_i) is added
  !> to its spin.  The sink's acceleration becomes the pair's centre-of-mass
  !> acceleration (M a_i + m a_a) / (M + m): until the next evaluation the
  !> forces of the last one act on the merged body as on its parts, so the
  !> total force stays zero and momentum stays conserved exactly.  Those
  !> forces' torque about the origin on the parts, less that of their sum at
  !> the centre of mass, (x_i - X) x M a_i + (x_a - X) x m a_a, is kept in
  !> `torque` and added to the spin with the next half kick, so angular
  !> momentum is conserved exactly too.  Particles are visited in `order`,
  !> so the result does not depend on the memory order.  accreted(a) = sink
  !> number, 0 otherwise.
  subroutine accrete(opt, n, x, v, acc, mass, frozen, order, sinks, accreted, count)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :), v(:, :), acc(:, :), mass(:)
    integer, intent(in) :: frozen(:), order(:)
    type(sink_state_t), intent(inout) :: sinks
    integer, intent(out) :: accreted(:)
    integer, intent(out) :: count
    real(dp) :: d(3), dv(3), r, e, best, radial, pair_phi, m_total, mu, l(3)
    real(dp) :: centre(3), arm_sink(3), arm_gas(3), force_sink(3), force_gas(3)
    integer :: k, a, i, target, nd
    nd = opt%ndim
    accreted(1:n) = 0
    count = 0
    if (sinks%n == 0) return
    ! Which sink takes each particle depends on the sinks at the start only.
    !$omp parallel do schedule(static) private(a, i, d, dv, r, e, best, target, radial, pair_phi)
    do k = 1, n
      a = order(k)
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
    ! Merge in the order of the sums (serial: each sink changes in turn).
    do k = 1, n
      a = order(k)
      i = accreted(a)
      if (i == 0) cycle
      count = count + 1
      d = 0.0_dp
      dv = 0.0_dp
      d(1:nd) = x(1:nd, a) - sinks%x(1:nd, i)
      dv(1:nd) = v(1:nd, a) - sinks%v(1:nd, i)
      m_total = sinks%mass(i) + mass(a)
      mu = sinks%mass(i)*mass(a)/m_total
      l = cross(d, dv)
      sinks%spin(:, i) = sinks%spin(:, i) + mu*l
      centre = 0.0_dp
      arm_sink = 0.0_dp
      arm_gas = 0.0_dp
      force_sink = 0.0_dp
      force_gas = 0.0_dp
      centre(1:nd) = (sinks%mass(i)*sinks%x(1:nd, i) + mass(a)*x(1:nd, a))/m_total
      arm_sink(1:nd) = sinks%x(1:nd, i) - centre(1:nd)
      arm_gas(1:nd) = x(1:nd, a) - centre(1:nd)
      force_sink(1:nd) = sinks%mass(i)*sinks%acc(1:nd, i)
      force_gas(1:nd) = mass(a)*acc(1:nd, a)
      sinks%torque(:, i) = sinks%torque(:, i) + cross(arm_sink, force_sink) &
                           + cross(arm_gas, force_gas)
      sinks%x(1:nd, i) = (sinks%mass(i)*sinks%x(1:nd, i) + mass(a)*x(1:nd, a))/m_total
      sinks%v(1:nd, i) = (sinks%mass(i)*sinks%v(1:nd, i) + mass(a)*v(1:nd, a))/m_total
      sinks%acc(1:nd, i) = (sinks%mass(i)*sinks%acc(1:nd, i) + mass(a)*acc(1:nd, a))/m_total
      sinks%mass(i) = m_total
    end do
  end subroutine accrete

  pure function cross(a, b) result(c)
    real(dp), intent(in) :: a(3), b(3)
    real(dp) :: c(3)
    c = [a(2)*b(3) - a(3)*b(2), a(3)*b(1) - a(1)*b(3), a(1)*b(2) - a(2)*b(1)]
  end function cross
end module sph_point_masses
