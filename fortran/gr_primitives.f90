!> General-relativistic SPH on a fixed metric: conversion between the
!> primitives (coordinate velocity v^i = dx^i/dt, rest-frame u, P, n) and the
!> evolved variables (canonical momentum S_i and energy epsilon per baryon,
!> computing-frame density N* = sqrt(-g) Theta n), units G = c = 1, for an
!> ideal gas P = (Gamma - 1) n u (seed lecture, "General-relativistic SPH",
!> eqs. 227-231; Rosswog 2010, Living Rev. Comput. Astrophys.; Liptai & Price
!> 2019, MNRAS 485, 819, sec. 2):
!>   Theta = (-g_mu_nu v^mu v^nu)^(-1/2),  v^mu = (1, v^i)   (eq. 228)
!>   S_i = Theta w g_i_mu v^mu,  w = 1 + u + P/n                (eq. 227)
!>   epsilon = S_i v^i + (1 + u)/Theta                          (eq. 230)
!> Vectors have three components; fewer dimensions leave the rest zero.
!>
!> Recovery.  With U_mu = Theta g_mu_nu v^nu the four-velocity, w U_i = S_i and
!> (from U_mu U^mu = -1 and eq. 230) w U_0 = -(epsilon + sqrt(-g) P / N*).  So
!> for a trial pressure P the covector p_mu = w U_mu is known, and
!>   w^2 = -g^mu_nu p_mu p_nu,   Q = g^0_nu p_nu = w Theta,   n = N* w / (sqrt(-g) Q),
!> and the EOS closes it:  f(P) = (Gamma - 1) n (w - 1) - Gamma P = 0.  In flat
!> space w = sqrt(D^2 - S^2), Q = D = epsilon + P/N: the SR recovery of
!> sph_sr_primitives, which the tests check to round-off.  f(0) > 0 when
!> w(0) > 1 (a state with u > 0), f -> -P as P -> infinity, and df/dP < 0
!> between, so Newton steps bracketed by bisection find the root.
!>
!> Test particles (dust: P = 0, w = 1) need no root: U_0 follows from S_i and
!> the normalisation g^mu_nu U_mu U_nu = -1 (geodesic_velocity).
!>
!> Recovery at a given entropy K = P / n^Gamma instead of epsilon
!> (gr_recover_entropy, for the accretion boundary): for a trial n,
!> w = 1 + Gamma/(Gamma - 1) K n^(Gamma-1) and U_i = S_i / w, whose normalisation
!> gives Theta = U^0 as for dust, and n = N* / (sqrt(-g) Theta(n)) is iterated
!> to its fixed point; the map contracts, with factor
!> |d ln Theta / d ln n| <= (Gamma - 1)(w - 1)/w < 1.
module sph_gr_primitives
  use sph_kinds, only: dp
  ! Failure codes shared with the SR recovery (one message table in sph_sr_step).
  use sph_sr_primitives, only: RECOVER_OK, RECOVER_NOT_FINITE, RECOVER_DENSITY, &
                               RECOVER_UNPHYSICAL, RECOVER_NO_CONVERGENCE
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  implicit none
  private

  public :: gr_conserved, gr_recover, gr_recover_entropy, geodesic_velocity, &
            generalised_lorentz

  !> A velocity that is not timelike in the metric (gr_conserved).
  integer, parameter, public :: RECOVER_SPACELIKE = 5

  real(dp), parameter :: pressure_tolerance = 4.0_dp*epsilon(1.0_dp)
  integer, parameter :: max_iterations = 200

contains

  !> Theta = (-g_mu_nu v^mu v^nu)^(-1/2); 0 when v is not timelike.
  pure real(dp) function generalised_lorentz(g, v) result(theta)
    real(dp), intent(in) :: g(0:3, 0:3), v(3)
    real(dp) :: vmu(0:3), norm
    vmu(0) = 1.0_dp
    vmu(1:3) = v
    norm = -dot_product(vmu, matmul(g, vmu))
    theta = 0.0_dp
    if (norm > 0.0_dp) theta = 1.0_dp/sqrt(norm)
  end function generalised_lorentz

  !> S_i, epsilon and Theta from v^i, u and N* (eqs. 227, 228, 230).
  !> failure = RECOVER_SPACELIKE when v is not timelike.
  pure subroutine gr_conserved(g, sqrt_minus_g, gas_gamma, v, u, density, momentum, energy, &
                               theta, failure)
    real(dp), intent(in) :: g(0:3, 0:3), sqrt_minus_g, gas_gamma, v(3), u, density
    real(dp), intent(out) :: momentum(3), energy, theta
    integer, intent(out) :: failure
    real(dp) :: vmu(0:3), rest_density, pressure, enthalpy
    integer :: i
    momentum = 0.0_dp
    energy = 0.0_dp
    theta = generalised_lorentz(g, v)
    if (.not. theta > 0.0_dp) then
      failure = RECOVER_SPACELIKE
      return
    end if
    failure = RECOVER_OK
    vmu(0) = 1.0_dp
    vmu(1:3) = v
    rest_density = density/(sqrt_minus_g*theta)
    pressure = (gas_gamma - 1.0_dp)*rest_density*u
    enthalpy = 1.0_dp + u + pressure/rest_density
    do i = 1, 3
      momentum(i) = theta*enthalpy*dot_product(g(i, :), vmu)
    end do
    energy = dot_product(momentum, v) + (1.0_dp + u)/theta
  end subroutine gr_conserved

  !> Primitives from (S_i, epsilon, N*) in the metric g^mu_nu, sqrt(-g).
  !> `pressure` holds a first guess on entry and the root on exit; on failure
  !> the outputs are left unchanged.
  pure subroutine gr_recover(g_inverse, sqrt_minus_g, gas_gamma, momentum, energy, density, &
                             v, u, pressure, theta, failure, iterations)
    real(dp), intent(in) :: g_inverse(0:3, 0:3), sqrt_minus_g, gas_gamma, momentum(3)
    real(dp), intent(in) :: energy, density
    real(dp), intent(inout) :: v(3), u, pressure, theta
    integer, intent(out) :: failure, iterations
    real(dp) :: k, p, w, q, n, invariant, cold_limit, scale
    integer :: i

    iterations = 0
    if (.not. (all(ieee_is_finite(momentum)) .and. ieee_is_finite(energy) .and. &
               ieee_is_finite(density))) then
      failure = RECOVER_NOT_FINITE
      return
    end if
    if (.not. density > 0.0_dp) then
      failure = RECOVER_DENSITY
      return
    end if
    k = sqrt_minus_g/density
    ! w(0)^2 - 1 = -g^mu_nu p_mu p_nu - 1 at P = 0: positive for u > 0 (in flat
    ! space epsilon^2 - S^2 - 1), zero within rounding for cold gas.
    call enthalpy_at(g_inverse, momentum, energy, k, 0.0_dp, w, q, invariant)
    invariant = invariant - 1.0_dp
    scale = energy*energy + dot_product(momentum, momentum)
    cold_limit = 8.0_dp*epsilon(1.0_dp)*scale
    if (.not. (q > 0.0_dp .and. invariant >= -cold_limit)) then
      failure = RECOVER_UNPHYSICAL
      return
    end if
    if (invariant <= cold_limit) then
      p = 0.0_dp
      failure = RECOVER_OK
    else
      ! w and Q come back at the root (at P = 0 they are those above).
      call root_find(g_inverse, momentum, energy, k, gas_gamma, pressure, p, w, q, failure, &
                     iterations)
    end if
    if (failure /= RECOVER_OK) return

    n = w/(k*q)
    theta = q/w
    do i = 1, 3
      ! U^i = g^i_mu p_mu / w, v^i = U^i / U^0 = g^i_mu p_mu / Q.
      v(i) = (g_inverse(i, 0)*(-(energy + k*p)) + dot_product(g_inverse(i, 1:3), momentum))/q
    end do
    pressure = p
    if (p > 0.0_dp) then
      u = p/((gas_gamma - 1.0_dp)*n)
    else
      u = 0.0_dp
    end if
  end subroutine gr_recover

  !> Primitives and epsilon of a gas particle from (S_i, K, N*) in the metric
  !> g^mu_nu, sqrt(-g), K = P / n^Gamma (see the module's notes); `theta`
  !> holds a first guess of Theta on entry.  On failure the outputs are left
  !> unchanged.
  pure subroutine gr_recover_entropy(g_inverse, sqrt_minus_g, gas_gamma, momentum, entropy, &
                                     density, v, u, pressure, theta, energy, failure)
    real(dp), intent(in) :: g_inverse(0:3, 0:3), sqrt_minus_g, gas_gamma, momentum(3)
    real(dp), intent(in) :: entropy, density
    real(dp), intent(inout) :: v(3), u, pressure, theta, energy
    integer, intent(out) :: failure
    real(dp) :: n, n_new, enthalpy, theta_n, v_n(3), dust_energy
    integer :: step

    if (.not. (all(ieee_is_finite(momentum)) .and. ieee_is_finite(entropy) .and. &
               ieee_is_finite(density) .and. ieee_is_finite(theta))) then
      failure = RECOVER_NOT_FINITE
      return
    end if
    if (.not. (density > 0.0_dp .and. entropy >= 0.0_dp .and. theta > 0.0_dp)) then
      failure = RECOVER_DENSITY
      return
    end if
    n = density/(sqrt_minus_g*theta)
    failure = RECOVER_NO_CONVERGENCE
    do step = 1, max_iterations
      enthalpy = 1.0_dp + gas_gamma/(gas_gamma - 1.0_dp)*entropy*n**(gas_gamma - 1.0_dp)
      call geodesic_velocity(g_inverse, momentum/enthalpy, v_n, theta_n, dust_energy, failure)
      if (failure /= RECOVER_OK) return
      n_new = density/(sqrt_minus_g*theta_n)
      if (abs(n_new - n) <= pressure_tolerance*n_new) then
        failure = RECOVER_OK
        exit
      end if
      n = n_new
      failure = RECOVER_NO_CONVERGENCE
    end do
    if (failure /= RECOVER_OK) return
    ! The state at the converged n (Theta, v and w of its last evaluation).
    n = n_new
    v = v_n
    theta = theta_n
    pressure = entropy*n**gas_gamma
    u = pressure/((gas_gamma - 1.0_dp)*n)
    energy = dot_product(momentum, v) + (1.0_dp + u)/theta   ! eq. 230
  end subroutine gr_recover_entropy

  !> w = sqrt(-g^mu_nu p_mu p_nu) (its square in w2) and Q = g^0_nu p_nu at
  !> pressure pp, p = (-(epsilon + k pp), S), k = sqrt(-g) / N*.
  pure subroutine enthalpy_at(g_inverse, momentum, energy, k, pp, w, q, w2)
    real(dp), intent(in) :: g_inverse(0:3, 0:3), momentum(3), energy, k, pp
    real(dp), intent(out) :: w, q, w2
    real(dp) :: p_low(0:3)
    p_low(0) = -(energy + k*pp)
    p_low(1:3) = momentum
    w2 = -dot_product(p_low, matmul(g_inverse, p_low))
    w = sqrt(max(w2, 0.0_dp))
    q = dot_product(g_inverse(0, :), p_low)
  end subroutine enthalpy_at

  !> Newton-Raphson on f(P), bracketed: [0, P_high] with P_high doubled until
  !> f < 0.  w and Q are returned at the root: each iterate's enthalpy_at
  !> serves both its convergence test and the next residual.
  pure subroutine root_find(g_inverse, momentum, energy, k, gas_gamma, guess, root, w, q, &
                            failure, iterations)
    real(dp), intent(in) :: g_inverse(0:3, 0:3), momentum(3), energy, k, gas_gamma, guess
    real(dp), intent(out) :: root, w, q
    integer, intent(out) :: failure, iterations
    real(dp) :: p_low, p_high, p_new, f, dfdp, tolerance, w2
    integer :: step
    iterations = 0
    p_low = 0.0_dp
    p_high = max((gas_gamma - 1.0_dp)*energy/k, tiny(1.0_dp))
    do step = 1, 200
      call enthalpy_at(g_inverse, momentum, energy, k, p_high, w, q, w2)
      call residual(g_inverse(0, 0), k, gas_gamma, p_high, w, q, f, dfdp)
      if (f < 0.0_dp) exit
      p_low = p_high
      p_high = 2.0_dp*p_high
    end do
    root = guess
    if (.not. (ieee_is_finite(root) .and. root > p_low .and. root < p_high)) &
      root = 0.5_dp*(p_low + p_high)
    call enthalpy_at(g_inverse, momentum, energy, k, root, w, q, w2)
    failure = RECOVER_NO_CONVERGENCE
    do step = 1, max_iterations
      iterations = step
      call residual(g_inverse(0, 0), k, gas_gamma, root, w, q, f, dfdp)
      if (f > 0.0_dp) then
        p_low = root
      else if (f < 0.0_dp) then
        p_high = root
      else
        failure = RECOVER_OK
        exit
      end if
      p_new = root - f/dfdp
      if (.not. (p_new > p_low .and. p_new < p_high)) p_new = 0.5_dp*(p_low + p_high)
      ! As in sph_sr_primitives: the attainable precision of P is limited by
      ! the conditioning Q^2 / w^2 of w (~Theta^2 for fast cold gas).
      call enthalpy_at(g_inverse, momentum, energy, k, p_new, w, q, w2)
      tolerance = pressure_tolerance*(1.0_dp + q*q/max(w2, tiny(1.0_dp)))
      if (abs(p_new - root) <= tolerance*p_new .or. p_high - p_low <= tolerance*p_high) then
        root = p_new
        failure = RECOVER_OK
        exit
      end if
      root = p_new
    end do
  end subroutine root_find

  !> f(P) = (Gamma - 1) n (w - 1) - Gamma P and, with dw/dP = Q k / w,
  !> dn/dP = 1/w + w g^00 / Q^2:  df/dP = (Gamma - 1)[(2w - 1)/w + w (w - 1) g^00 / Q^2] - Gamma,
  !> from w and Q at P (enthalpy_at) and g^00.
  pure subroutine residual(g00, k, gas_gamma, pp, w, q, ff, dff)
    real(dp), intent(in) :: g00, k, gas_gamma, pp, w, q
    real(dp), intent(out) :: ff, dff
    real(dp) :: n
    n = w/(k*q)
    ff = (gas_gamma - 1.0_dp)*n*(w - 1.0_dp) - gas_gamma*pp
    dff = (gas_gamma - 1.0_dp)*((2.0_dp*w - 1.0_dp)/w + w*(w - 1.0_dp)*g00/q**2) - gas_gamma
  end subroutine residual

  !> A test particle (dust, w = 1): from U_i = S_i and g^mu_nu U_mu U_nu = -1,
  !> the future-directed root U_0 = (sqrt(B^2 - A C) - B)/A with A = g^00,
  !> B = g^0i S_i, C = g^ij S_i S_j + 1 gives U^0 = Theta = sqrt(B^2 - A C),
  !> v^i = (g^i0 U_0 + g^ij S_j) / Theta and epsilon = -U_0 (eq. 230 with u = 0).
  pure subroutine geodesic_velocity(g_inverse, momentum, v, theta, energy, failure)
    real(dp), intent(in) :: g_inverse(0:3, 0:3), momentum(3)
    real(dp), intent(out) :: v(3), theta, energy
    integer, intent(out) :: failure
    real(dp) :: aa, bb, cc, disc, u_0
    integer :: i
    v = 0.0_dp
    theta = 1.0_dp
    energy = 1.0_dp
    if (.not. all(ieee_is_finite(momentum))) then
      failure = RECOVER_NOT_FINITE
      return
    end if
    aa = g_inverse(0, 0)
    bb = dot_product(g_inverse(0, 1:3), momentum)
    cc = dot_product(momentum, matmul(g_inverse(1:3, 1:3), momentum)) + 1.0_dp
    disc = bb*bb - aa*cc
    ! g^00 = -1 - f < 0 everywhere in the Kerr-Schild form, so disc > 0 for any real S.
    if (.not. (aa < 0.0_dp .and. disc > 0.0_dp)) then
      failure = RECOVER_UNPHYSICAL
      return
    end if
    failure = RECOVER_OK
    theta = sqrt(disc)
    u_0 = (theta - bb)/aa
    do i = 1, 3
      v(i) = (g_inverse(i, 0)*u_0 + dot_product(g_inverse(i, 1:3), momentum))/theta
    end do
    energy = -u_0
  end subroutine geodesic_velocity
end module sph_gr_primitives
