!> Fixed background metrics of general-relativistic SPH, units G = c = 1,
!> signature (-,+,+,+), coordinates (t, x, y, z) with the hole at the origin.
!>
!> Kerr in Cartesian Kerr-Schild form (Kerr & Schild 1965; e.g. Visser 2007,
!> arXiv:0706.0622, eq. 40):
!>   g_mu_nu = eta_mu_nu + f l_mu l_nu,   f = 2 M r^3 / (r^4 + a^2 z^2),
!>   l_mu = (1, (r x + a y)/(r^2 + a^2), (r y - a x)/(r^2 + a^2), z/r),
!> with r the spheroidal radius, x^2 + y^2 + z^2 = r^2 + a^2 (1 - z^2/r^2),
!>   r^2 = (b + sqrt(b^2 + 4 a^2 z^2)) / 2,   b = x^2 + y^2 + z^2 - a^2.
!> l is null for both eta and g, so the inverse is g^mu_nu = eta^mu_nu - f l^mu l^nu
!> (l^mu = eta^mu_nu l_nu) and det g = -1: sqrt(-g) = 1 everywhere.  The form
!> is regular across the horizon r_+ = M + sqrt(M^2 - a^2), so particles can
!> be followed until an accretion radius inside it.  a = chi M > 0 rotates the
!> hole in the +phi direction (g_t_phi = -f a (x^2 + y^2)/(r^2 + a^2) < 0, as
!> in Boyer-Lindquist).  Schwarzschild is a = 0 (r = |x|), Minkowski f = 0.
!>
!> Flat space in a frame moving at velocity V (x' = x - V t, t' = t; a test of
!> the lapse and shift terms with a known solution):
!>   g_00 = -(1 - V^2), g_0i = V_i, g_ij = delta_ij;
!>   g^00 = -1, g^0i = V^i, g^ij = delta_ij - V^i V^j;  det g = -1.
!>
!> Pure functions of a small derived type: the GR step calls metric_at once
!> per particle, never inside a pair loop.
module sph_metric
  use sph_kinds, only: dp
  implicit none
  private

  integer, parameter, public :: METRIC_MINKOWSKI = 0
  integer, parameter, public :: METRIC_SCHWARZSCHILD = 1
  integer, parameter, public :: METRIC_KERR = 2
  integer, parameter, public :: METRIC_MOVING_FRAME = 3

  !> The background: its kind, the hole's mass M and dimensionless spin chi = a / M.
  type, public :: metric_t
    integer :: kind = METRIC_MINKOWSKI
    real(dp) :: mass = 0.0_dp
    real(dp) :: spin = 0.0_dp
    real(dp) :: frame_velocity(3) = 0.0_dp   !< V of the moving frame
  end type metric_t

  public :: metric_at, metric_derivatives, spheroidal_radius, horizon_radius, is_curved

contains

  !> Whether the metric has a hole (Schwarzschild, Kerr): flat ones have no
  !> source terms and no orbit time step.
  pure logical function is_curved(m)
    type(metric_t), intent(in) :: m
    is_curved = m%kind == METRIC_SCHWARZSCHILD .or. m%kind == METRIC_KERR
  end function is_curved

  !> The spin parameter a = chi M (zero unless Kerr).
  pure real(dp) function spin_length(m) result(a)
    type(metric_t), intent(in) :: m
    a = 0.0_dp
    if (m%kind == METRIC_KERR) a = m%spin*m%mass
  end function spin_length

  !> Outer horizon r_+ = M + sqrt(M^2 - a^2) (0 for Minkowski).
  pure real(dp) function horizon_radius(m) result(r_plus)
    type(metric_t), intent(in) :: m
    real(dp) :: a
    r_plus = 0.0_dp
    if (m%kind == METRIC_MINKOWSKI .or. m%kind == METRIC_MOVING_FRAME) return
    a = spin_length(m)
    r_plus = m%mass + sqrt(max(m%mass**2 - a**2, 0.0_dp))
  end function horizon_radius

  !> Spheroidal (Boyer-Lindquist) radius r of the point x; |x| when a = 0.
  pure real(dp) function spheroidal_radius(m, x) result(r)
    type(metric_t), intent(in) :: m
    real(dp), intent(in) :: x(3)
    real(dp) :: a, b
    a = spin_length(m)
    if (a == 0.0_dp) then
      r = norm2(x)
      return
    end if
    b = dot_product(x, x) - a*a
    ! The larger root of r^4 - b r^2 - a^2 z^2 = 0, in the form without
    ! cancellation for b < 0 (near the ring).
    if (b >= 0.0_dp) then
      r = sqrt(0.5_dp*(b + sqrt(b*b + 4.0_dp*a*a*x(3)**2)))
    else
      r = sqrt(2.0_dp*a*a*x(3)**2/(sqrt(b*b + 4.0_dp*a*a*x(3)**2) - b))
    end if
  end function spheroidal_radius

  !> f and l_mu of the Kerr-Schild form at x (f = 0 for Minkowski).
  pure subroutine kerr_schild_parts(m, x, f, l)
    type(metric_t), intent(in) :: m
    real(dp), intent(in) :: x(3)
    real(dp), intent(out) :: f, l(0:3)
    real(dp) :: a, r, r2a2
    l = [1.0_dp, 0.0_dp, 0.0_dp, 0.0_dp]
    f = 0.0_dp
    if (m%kind == METRIC_MINKOWSKI .or. m%kind == METRIC_MOVING_FRAME) return
    a = spin_length(m)
    r = spheroidal_radius(m, x)
    r2a2 = r*r + a*a
    f = 2.0_dp*m%mass*r**3/(r**4 + a*a*x(3)**2)
    l(1) = (r*x(1) + a*x(2))/r2a2
    l(2) = (r*x(2) - a*x(1))/r2a2
    l(3) = x(3)/r
  end subroutine kerr_schild_parts

  !> g_mu_nu, g^mu_nu and sqrt(-g) at the spatial point x (indices 0:3, 0 = t).
  pure subroutine metric_at(m, x, g, g_inverse, sqrt_minus_g)
    type(metric_t), intent(in) :: m
    real(dp), intent(in) :: x(3)
    real(dp), intent(out) :: g(0:3, 0:3), g_inverse(0:3, 0:3), sqrt_minus_g
    real(dp) :: f, l(0:3), l_up(0:3)
    integer :: mu, nu
    call kerr_schild_parts(m, x, f, l)
    l_up = l
    l_up(0) = -l(0)
    do nu = 0, 3
      do mu = 0, 3
        g(mu, nu) = f*(l(mu)*l(nu))
        g_inverse(mu, nu) = -f*(l_up(mu)*l_up(nu))
      end do
    end do
    g(0, 0) = g(0, 0) - 1.0_dp
    g_inverse(0, 0) = g_inverse(0, 0) - 1.0_dp
    do mu = 1, 3
      g(mu, mu) = g(mu, mu) + 1.0_dp
      g_inverse(mu, mu) = g_inverse(mu, mu) + 1.0_dp
    end do
    sqrt_minus_g = 1.0_dp
    if (m%kind /= METRIC_MOVING_FRAME) return
    associate (w => m%frame_velocity)
      g(0, 0) = -(1.0_dp - dot_product(w, w))
      g(0, 1:3) = w
      g(1:3, 0) = w
      g_inverse(0, 1:3) = w
      g_inverse(1:3, 0) = w
      do nu = 1, 3
        do mu = 1, 3
          g_inverse(mu, nu) = g_inverse(mu, nu) - w(mu)*w(nu)
        end do
      end do
    end associate
  end subroutine metric_at

  !> dg(mu, nu, i) = d g_mu_nu / d x^i at x (the metrics are static: no d/dt).
  !> From g = eta + f l l:  d_i g = (d_i f) l l + f (d_i l l + l d_i l), with
  !> d_i r = (x_i r^2 + a^2 z delta_i3) / (r s),  s = sqrt(b^2 + 4 a^2 z^2) = 2 r^2 - b
  !> (differentiating r^4 - b r^2 - a^2 z^2 = 0).
  pure subroutine metric_derivatives(m, x, dg)
    type(metric_t), intent(in) :: m
    real(dp), intent(in) :: x(3)
    real(dp), intent(out) :: dg(0:3, 0:3, 3)
    real(dp) :: a, r, b, s, r2a2, sigma, f, l(0:3), dr(3), df(3), dl(0:3, 3)
    integer :: i, mu, nu

    dg = 0.0_dp
    if (m%kind == METRIC_MINKOWSKI .or. m%kind == METRIC_MOVING_FRAME) return
    a = spin_length(m)
    call kerr_schild_parts(m, x, f, l)
    r = spheroidal_radius(m, x)
    b = dot_product(x, x) - a*a
    s = 2.0_dp*r*r - b
    dr = x*r*r
    dr(3) = dr(3) + a*a*x(3)
    dr = dr/(r*s)
    r2a2 = r*r + a*a
    sigma = r**4 + a*a*x(3)**2
    do i = 1, 3
      df(i) = 2.0_dp*m%mass*(3.0_dp*r*r*dr(i)*sigma - r**3*(4.0_dp*r**3*dr(i))) / sigma**2
    end do
    df(3) = df(3) - 2.0_dp*m%mass*r**3*2.0_dp*a*a*x(3)/sigma**2
    dl(0, :) = 0.0_dp
    do i = 1, 3
      dl(1, i) = (dr(i)*x(1))/r2a2 - (r*x(1) + a*x(2))*2.0_dp*r*dr(i)/r2a2**2
      dl(2, i) = (dr(i)*x(2))/r2a2 - (r*x(2) - a*x(1))*2.0_dp*r*dr(i)/r2a2**2
      dl(3, i) = -x(3)*dr(i)/r**2
    end do
    dl(1, 1) = dl(1, 1) + r/r2a2
    dl(1, 2) = dl(1, 2) + a/r2a2
    dl(2, 2) = dl(2, 2) + r/r2a2
    dl(2, 1) = dl(2, 1) - a/r2a2
    dl(3, 3) = dl(3, 3) + 1.0_dp/r
    do i = 1, 3
      do nu = 0, 3
        do mu = 0, 3
          dg(mu, nu, i) = df(i)*(l(mu)*l(nu)) + f*(dl(mu, i)*l(nu) + l(mu)*dl(nu, i))
        end do
      end do
    end do
  end subroutine metric_derivatives
end module sph_metric
