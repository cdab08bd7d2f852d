!> Newtonian SPH accelerations and heating rates.
!>
!> Variational form (seed lecture, "Summary SPH from variational principle";
!> Springel & Hernquist 2002; Price 2012, eqs. 62-63):
!>   dv_a/dt = -sum_b m_b [ P_a/(Omega_a rho_a^2) grad_a W_ab(h_a)
!>                        + P_b/(Omega_b rho_b^2) grad_a W_ab(h_b) ]
!>   du_a/dt =  P_a/(Omega_a rho_a^2) sum_b m_b v_ab . grad_a W_ab(h_a)
!> Artificial viscosity in signal-velocity form (Monaghan 1997; Price et al.
!> 2018, eqs. 40-41) enters as an extra pressure per pair,
!>   q_ab^a = -1/2 rho_a v_sig,a (v_ab . e_ab),  v_sig,a = alpha_a c_a + beta |v_ab . e_ab|
!> for approaching pairs, with the same symmetry as P, so that its heating is
!> exactly the kinetic energy it removes and total energy is conserved.
!> Vanilla form (seed lecture, "Summary vanilla ice SPH") uses kernel-averaged
!> gradients and Monaghan's (1992) Pi_ab.  Artificial conductivity follows
!> Price (2008, eq. 28) with v_sig,u = sqrt(|P_a - P_b| / rho_ab); it moves
!> energy between pairs antisymmetrically and so conserves it too.
!>
!> Generalised volumes V = X / kappa, kappa_a = sum_b X_b W_ab(h_a) (Hopkins
!> 2013, eqs. 9-10; Rosswog 2015), follow from the same Lagrangian with X held
!> fixed during the evaluation:
!>   m_a dv_a/dt = -sum_b X_a X_b [ P_a/(Omega_a kappa_a^2) grad_a W_ab(h_a)
!>                                + P_b/(Omega_b kappa_b^2) grad_a W_ab(h_b) ]
!>   m_a du_a/dt = X_a P_a/(Omega_a kappa_a^2) sum_b X_b v_ab . grad_a W_ab(h_a)
!> (X = m: the equations above).  Matrix gradients replace grad_a W_ab(h_a)/Omega_a
!> by G_a = C_a (r_b - r_a) W_ab(h_a) and grad_a W_ab(h_b)/Omega_b by
!> G_b = C_b (r_b - r_a) W_ab(h_b) (Garcia-Senz et al. 2012, "IAD_0"; Rosswog
!> 2015): both change sign under a <-> b, so momentum and energy stay exactly
!> conserved, and the dissipation terms use the same G.
!>
!> With reconstruction, the viscous terms see the velocities extrapolated
!> from each particle to the pair midpoint with its velocity gradient and a
!> van Leer limiter (Frontiere, Raskin & Owen 2017; Rosswog 2020, MAGMA2):
!>   v_a* = v_a - Phi_ab/2 (grad v)_a . r_ab,  v_b* = v_b + Phi_ab/2 (grad v)_b . r_ab,
!>   Phi_ab = max(0, min(1, 4 A/(1 + A)^2)),  A = r_ab.(grad v)_a.r_ab / r_ab.(grad v)_b.r_ab,
!> so that the viscosity fades in smooth flow and stays at shocks.  v_a* - v_b*
!> changes sign under a <-> b and Phi_ab does not (A -> 1/A), so the pair
!> pressure keeps its symmetry and energy stays conserved.  The approach
!> speed it gives is clipped to [v_ab.e_ab, 0] for approaching pairs and to
!> zero for separating ones: it can only weaken the viscosity.
!>
!> Every loop is of gather type (particle a only writes its own entries).
module sph_hydro
  use sph_kinds, only: dp
  use sph_config, only: sph_options_t, FORM_VARIATIONAL, uses_cullen_dehnen, &
                        GRADIENT_MATRIX, RECONSTRUCTION_VAN_LEER, COND_SWITCH_PRICE, &
                        COND_SIGNAL_PRICE, COND_SIGNAL_LINEAR, COND_SIGNAL_VELOCITY, &
                        COND_SIGNAL_APPROACH_LINEAR
  use sph_kernels, only: kernel_support, kernel_normalisation, kernel_shape, kernel_shape_many
  use sph_neighbours, only: cell_grid_t, neighbour_list_t, find_neighbours, reserve_list
  implicit none
  private

  public :: compute_forces

  !> What the pair loop reads of a neighbour, one column per grid slot (cell
  !> order), so that the neighbours of a particle lie close in memory.
  integer, parameter :: P_VELOCITY = 1   !< 1..3, zero beyond ndim
  integer, parameter :: P_H = 4, P_RHO = 5, P_PRESSURE = 6, P_SOUND = 7, P_ALPHA = 8
  integer, parameter :: P_OMEGA = 9, P_KAPPA = 10, P_WEIGHT = 11, P_MASS = 12, P_U = 13
  integer, parameter :: P_ALPHA_U = 14
  integer, parameter :: P_SIGNED_MASS = 15   !< sign(div v) m, for the Cullen & Dehnen ratio
  integer, parameter :: P_INV_H = 16         !< 1/h, once per particle rather than per pair
  integer, parameter :: NPACKED = 16
  real(dp), allocatable, save :: packed(:, :)

  !> Softening of mu_ab in Monaghan's Pi_ab (epsilon h^2 in the seed's formula).
  real(dp), parameter :: mu_softening = 0.01_dp

contains

  !> Accelerations, heating rates and per-particle diagnostics for the switches:
  !> the largest pairwise signal speed max_b [(c_a + c_b)/2 - min(0, v_ab . e_ab)],
  !> the Laplacian of u (Brookshaw 1985)
  !> and the Cullen & Dehnen (2010) divergence-sign ratio R.
  subroutine compute_forces(opt, grid, n, x, v, mass, weight, u, h, rho, omega, kappa, &
                            matrix, velocity_gradient, pressure, sound_speed, alpha, &
                            alpha_u, divv, frozen, acc, dudt, signal_speed, laplacian_u, &
                            sign_ratio, active)
    type(sph_options_t), intent(in) :: opt
    type(cell_grid_t), intent(in) :: grid
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :), v(:, :), mass(:), weight(:), u(:), h(:), rho(:), omega(:)
    real(dp), intent(in) :: kappa(:), matrix(:, :), velocity_gradient(:, :)
    real(dp), intent(in) :: pressure(:), sound_speed(:), alpha(:), alpha_u(:), divv(:)
    integer, intent(in) :: frozen(:)
    real(dp), intent(inout) :: acc(:, :), dudt(:), signal_speed(:), laplacian_u(:), sign_ratio(:)
    !> With it, forces act on particles 1..active only; the others (a halo of
    !> copies owned by another process) are neighbours and keep their values.
    integer, intent(in), optional :: active

    integer :: slot, b, i, j, moved
    !> The velocity gradients in cell order too, as 3 x 3 tensors, for the
    !> reconstruction's pass over each list: like `packed`, a particle's
    !> neighbours are then close in memory whatever the particles' order.
    real(dp), allocatable :: packed_gradient(:, :)

    ! Allocated once for the largest N seen (never inside the loops).
    if (allocated(packed)) then
      if (size(packed, 2) < n) deallocate (packed)
    end if
    if (.not. allocated(packed)) allocate (packed(NPACKED, max(n, 1)))
    !$omp parallel do schedule(static) private(b, i)
    do slot = 1, n
      b = grid%members(slot)
      packed(P_VELOCITY:P_VELOCITY + 2, slot) = 0.0_dp
      do i = 1, opt%ndim
        packed(P_VELOCITY + i - 1, slot) = v(i, b)
      end do
      packed(P_H, slot) = h(b)
      packed(P_INV_H, slot) = 1.0_dp/h(b)
      packed(P_RHO, slot) = rho(b)
      packed(P_PRESSURE, slot) = pressure(b)
      packed(P_SOUND, slot) = sound_speed(b)
      packed(P_ALPHA, slot) = alpha(b)
      packed(P_OMEGA, slot) = omega(b)
      packed(P_KAPPA, slot) = kappa(b)
      packed(P_WEIGHT, slot) = weight(b)
      packed(P_MASS, slot) = mass(b)
      packed(P_U, slot) = u(b)
      packed(P_ALPHA_U, slot) = alpha_u(b)
      packed(P_SIGNED_MASS, slot) = sign(1.0_dp, divv(b))*mass(b)
    end do
    !$omp end parallel do
    if (opt%reconstruction == RECONSTRUCTION_VAN_LEER) then
      allocate (packed_gradient(9, max(n, 1)))
      !$omp parallel do schedule(static) private(b, i, j)
      do slot = 1, n
        b = grid%members(slot)
        packed_gradient(:, slot) = 0.0_dp
        do j = 1, opt%ndim
          do i = 1, opt%ndim
            packed_gradient(i + 3*(j - 1), slot) = velocity_gradient(i + opt%ndim*(j - 1), b)
          end do
        end do
      end do
      !$omp end parallel do
    else
      allocate (packed_gradient(1, 1))
    end if

    moved = n
    if (present(active)) moved = active
    !$omp parallel default(shared)
    call force_worker()
    !$omp end parallel

  contains

    subroutine force_worker()
      type(neighbour_list_t) :: list
      integer :: a, visit
      call reserve_list(list, 512)
      ! Consecutive queries visit the same cells (grid%visit).
      !$omp do schedule(dynamic, 32)
      do visit = 1, n
        a = grid%visit(visit)
        if (a > moved) cycle
        if (frozen(a) /= 0) then
          acc(:, a) = 0.0_dp
          dudt(a) = 0.0_dp
          signal_speed(a) = sound_speed(a)
          laplacian_u(a) = 0.0_dp
          sign_ratio(a) = 0.0_dp
          cycle
        end if
        call force_on_particle(a, list)
      end do
      !$omp end do
    end subroutine force_worker

    subroutine force_on_particle(a, list)
      integer, intent(in) :: a
      type(neighbour_list_t), intent(inout) :: list
      real(dp) :: support, sigma, pos(3), va(3), vb(3), dx(3), acc_a(3)
      real(dp) :: r, r2, vdotr, fb, dfa, dfb, wa, ha, hb, inv_ha, inv_hb
      real(dp) :: grad_a, grad_b, term_a, term_b, q_a, q_b, du_a, vsig_max
      real(dp) :: rho_ab, h_ab, mu, pi_ab, grad_mean, vsig_u, lap_u, ratio, alpha_ab
      real(dp) :: c_a(3, 3), c_b(3, 3), g_a(3), g_b(3), separation(3), w_a, w_b, du_cond
      real(dp) :: dvdx_a(3, 3)
      real(dp) :: v_visc, inv_ha_dim, inv_ha_grad, inv_r, inv_rho_ab
      real(dp) :: grad_h_factor_a
      integer :: k, b, sb, i, ndim
      logical :: variational, need_ratio, use_matrix, reconstruct, need_laplacian

      ndim = opt%ndim
      support = kernel_support(opt%kernel)
      sigma = kernel_normalisation(opt%kernel, ndim)
      variational = opt%formulation == FORM_VARIATIONAL
      need_ratio = uses_cullen_dehnen(opt)
      use_matrix = opt%gradient == GRADIENT_MATRIX
      reconstruct = opt%reconstruction == RECONSTRUCTION_VAN_LEER
      need_laplacian = opt%cond_switch == COND_SWITCH_PRICE
      dvdx_a = 0.0_dp
      if (reconstruct) &
        dvdx_a(1:ndim, 1:ndim) = reshape(velocity_gradient(1:ndim*ndim, a), [ndim, ndim])
      c_a = 0.0_dp
      c_b = 0.0_dp
      if (use_matrix) c_a(1:ndim, 1:ndim) = reshape(matrix(1:ndim*ndim, a), [ndim, ndim])
      g_a = 0.0_dp
      g_b = 0.0_dp
      separation = 0.0_dp
      pos = 0.0_dp
      pos(1:ndim) = x(1:ndim, a)
      va = 0.0_dp
      va(1:ndim) = v(1:ndim, a)
      vb = 0.0_dp
      ha = h(a)
      inv_ha = 1.0_dp/ha

      call find_neighbours(grid, pos, 0.0_dp, a, list, h_self=ha, support=support)
      ! Kernel shapes at h_a (list%f, list%dfdq) and at h_b (list%f_b,
      ! list%dfdq_b) for the whole list, before the pair loop.
      do k = 1, list%count
        list%q(k) = list%r(k)*inv_ha
      end do
      call kernel_shape_many(opt%kernel, ndim, list%count, list%q, list%f, list%dfdq)
      do k = 1, list%count
        list%inv_h_b(k) = packed(P_INV_H, list%slot(k))
        list%q(k) = list%r(k)*list%inv_h_b(k)
      end do
      call kernel_shape_many(opt%kernel, ndim, list%count, list%q, list%f_b, list%dfdq_b)
      inv_ha_dim = power(inv_ha, ndim)
      grad_h_factor_a = 1.0_dp/(omega(a)*kappa(a)**2)
      inv_ha_grad = power(inv_ha, ndim + 1)

      acc_a = 0.0_dp
      du_a = 0.0_dp
      du_cond = 0.0_dp
      vsig_max = sound_speed(a)
      lap_u = 0.0_dp
      ratio = 0.0_dp
      if (need_ratio) then
        call kernel_shape(opt%kernel, ndim, 0.0_dp, wa, dfa)
        ratio = sign(1.0_dp, divv(a))*mass(a)*wa
      end if

      ! The approach speeds the viscosity sees with the reconstruction first,
      ! in list%pair_terms(:, 10); both pair loops below read them.
      if (variational .and. reconstruct) &
        call reconstructed_approaches(list%count, list%slot, list%flip, list%r, list%dx(:, 1), &
                                      list%dx(:, 2), list%dx(:, 3), packed, packed_gradient, va, &
                                      dvdx_a, list%pair_terms(:, 10))

      if (variational .and. .not. use_matrix) then
        ! The terms of the general loop below for kernel gradients, as passes
        ! over the list without branches, which the compiler vectorises
        ! (gathering from `packed`); the sums then run in list order, so the
        ! results are the same bits as the general loop's.
        select case (ndim)   ! list%q = power(1/h_b, D + 1)
        case (1)
          do k = 1, list%count
            list%q(k) = list%inv_h_b(k)*list%inv_h_b(k)
          end do
        case (2)
          do k = 1, list%count
            list%q(k) = list%inv_h_b(k)*(list%inv_h_b(k)*list%inv_h_b(k))
          end do
        case default
          do k = 1, list%count
            list%q(k) = (list%inv_h_b(k)*list%inv_h_b(k))*(list%inv_h_b(k)*list%inv_h_b(k))
          end do
        end select
        call kernel_gradient_pair_terms(list%count, list%slot, list%flip, list%r, list%dx(:, 1), &
                                        list%dx(:, 2), list%dx(:, 3), &
                                        list%dfdq, list%dfdq_b, list%q, packed, va, &
                                        sigma*inv_ha_grad, sigma, grad_h_factor_a, opt%beta, &
                                        rho(a), pressure(a), sound_speed(a), alpha(a), &
                                        alpha_u(a), omega(a), u(a), opt%cond_signal, &
                                        reconstruct, list%pair_terms(:, 10), &
                                        list%pair_terms(:, 1), &
                                        list%pair_terms(:, 2), list%pair_terms(:, 3), &
                                        list%pair_terms(:, 4), list%pair_terms(:, 5), &
                                        list%pair_terms(:, 6), list%pair_terms(:, 7), &
                                        list%pair_terms(:, 8), list%pair_terms(:, 9))
        do k = 1, list%count
          acc_a(1) = acc_a(1) - list%pair_terms(k, 1)
          acc_a(2) = acc_a(2) - list%pair_terms(k, 2)
          acc_a(3) = acc_a(3) - list%pair_terms(k, 3)
          du_a = du_a + list%pair_terms(k, 4)
          vsig_max = max(vsig_max, list%pair_terms(k, 7))
        end do
        if (need_ratio) then
          do k = 1, list%count
            ratio = ratio + packed(P_SIGNED_MASS, list%slot(k))*list%f(k)
          end do
        end if
        if (opt%alpha_u > 0.0_dp) then
          do k = 1, list%count
            du_cond = du_cond + list%pair_terms(k, 5)
          end do
        end if
        if (need_laplacian) then
          do k = 1, list%count
            lap_u = lap_u + list%pair_terms(k, 6)
          end do
        end if
      else
        do k = 1, list%count
          b = list%index(k)
          sb = list%slot(k)
          hb = packed(P_H, sb)
          r = list%r(k)
          r2 = r*r
          inv_r = 1.0_dp/r
          dx = list%dx(k, :)*inv_r      ! unit vector e_ab
          ! A mirror image has flipped velocity components; zero beyond ndim.
          do i = 1, ndim
            vb(i) = packed(P_VELOCITY + i - 1, sb)
            if (btest(list%flip(k), i - 1)) vb(i) = -vb(i)
          end do
          vdotr = dot_product(va - vb, dx)
          inv_hb = list%inv_h_b(k)
          ! dW/dr for each smoothing length (zero outside the support).
          wa = list%f(k)
          dfa = list%dfdq(k)
          fb = list%f_b(k)
          dfb = list%dfdq_b(k)
          grad_a = sigma*inv_ha_grad*dfa
          grad_b = sigma*power(inv_hb, ndim + 1)*dfb
          if (need_ratio) ratio = ratio + packed(P_SIGNED_MASS, sb)*wa

          if (variational) then
            ! Approach speed seen by the viscosity (reconstructed or not).
            v_visc = vdotr
            if (reconstruct) v_visc = list%pair_terms(k, 10)
            q_a = 0.0_dp
            q_b = 0.0_dp
            if (v_visc < 0.0_dp) then
              q_a = -0.5_dp*rho(a)*(alpha(a)*sound_speed(a) - opt%beta*v_visc)*v_visc
              q_b = -0.5_dp*packed(P_RHO, sb)*(packed(P_ALPHA, sb)*packed(P_SOUND, sb) &
                                              - opt%beta*v_visc)*v_visc
            end if
            if (use_matrix) then
              ! G = C (r_b - r_a) W; C_b of a mirror image is reflected too.
              c_b = image_tensor(ndim, matrix(:, b), list%flip(k))
              separation(1:ndim) = -list%dx(k, 1:ndim)
              w_a = sigma*inv_ha_dim*wa
              w_b = sigma*power(inv_hb, ndim)*fb
              g_a = matmul(c_a, separation)*w_a
              g_b = matmul(c_b, separation)*w_b
              term_a = (pressure(a) + q_a)/kappa(a)**2
              term_b = (packed(P_PRESSURE, sb) + q_b)/packed(P_KAPPA, sb)**2
              acc_a = acc_a - packed(P_WEIGHT, sb)*(term_a*g_a + term_b*g_b)
              du_a = du_a + packed(P_WEIGHT, sb)*term_a*dot_product(va - vb, g_a)
              grad_mean = 0.5_dp*dot_product(g_a + g_b, dx)
            else
              term_a = (pressure(a) + q_a)*grad_h_factor_a
              term_b = (packed(P_PRESSURE, sb) + q_b) &
                       /(packed(P_OMEGA, sb)*packed(P_KAPPA, sb)**2)
              acc_a = acc_a - packed(P_WEIGHT, sb)*(term_a*grad_a + term_b*grad_b)*dx
              du_a = du_a + packed(P_WEIGHT, sb)*term_a*grad_a*vdotr
              grad_mean = 0.5_dp*(grad_a/omega(a) + grad_b/packed(P_OMEGA, sb))
            end if
          else
            grad_mean = 0.5_dp*(grad_a + grad_b)
            pi_ab = 0.0_dp
            if (vdotr < 0.0_dp) then
              h_ab = 0.5_dp*(ha + hb)
              rho_ab = 0.5_dp*(rho(a) + packed(P_RHO, sb))
              alpha_ab = 0.5_dp*(alpha(a) + packed(P_ALPHA, sb))
              mu = h_ab*vdotr*r/(r2 + mu_softening*h_ab**2)
              pi_ab = (-alpha_ab*0.5_dp*(sound_speed(a) + packed(P_SOUND, sb))*mu &
                       + opt%beta*mu**2)/rho_ab
            end if
            term_a = pressure(a)/rho(a)**2
            term_b = packed(P_PRESSURE, sb)/packed(P_RHO, sb)**2
            acc_a = acc_a - packed(P_MASS, sb)*(term_a + term_b + pi_ab)*grad_mean*dx
            du_a = du_a + packed(P_MASS, sb)*(term_a + 0.5_dp*pi_ab)*grad_mean*vdotr
          end if

          ! Artificial conductivity (Price 2008): heat flows down the u gradient.
          if (opt%alpha_u > 0.0_dp) then
            inv_rho_ab = 2.0_dp/(rho(a) + packed(P_RHO, sb))
            vsig_u = conduction_signal(abs(pressure(a) - packed(P_PRESSURE, sb)), inv_rho_ab, &
                                       0.5_dp*(sound_speed(a) + packed(P_SOUND, sb)), vdotr, &
                                       opt%cond_signal)
            du_cond = du_cond + packed(P_MASS, sb)*0.5_dp*(alpha_u(a) + packed(P_ALPHA_U, sb)) &
                      *vsig_u*(u(a) - packed(P_U, sb))*grad_mean*inv_rho_ab
          end if
          ! Brookshaw (1985) Laplacian, for the conductivity switch only.
          if (need_laplacian) lap_u = lap_u + 2.0_dp*packed(P_MASS, sb)/packed(P_RHO, sb) &
                                      *(u(a) - packed(P_U, sb))*grad_a*inv_r

          ! Signal speed of Cullen & Dehnen (2010, eq. 13): used by their switch
          ! and by the Courant condition.
          vsig_max = max(vsig_max, &
                         0.5_dp*(sound_speed(a) + packed(P_SOUND, sb)) - min(vdotr, 0.0_dp))
        end do
      end if

      ! The factor X_a / m_a of the generalised-volume equations (1 for X = m).
      acc(1:ndim, a) = weight(a)/mass(a)*acc_a(1:ndim)
      dudt(a) = weight(a)/mass(a)*du_a + du_cond
      signal_speed(a) = vsig_max
      laplacian_u(a) = lap_u
      sign_ratio(a) = ratio*sigma*inv_ha_dim/rho(a)
    end subroutine force_on_particle

    !> base**exponent for exponent 1..4 by the same multiplications as the
    !> compiler's integer power (so the same bits), without a library call.
    pure real(dp) function power(base, exponent)
      real(dp), intent(in) :: base
      integer, intent(in) :: exponent
      select case (exponent)
      case (1)
        power = base
      case (2)
        power = base*base
      case (3)
        power = base*(base*base)
      case default
        power = (base*base)*(base*base)
      end select
    end function power

  end subroutine compute_forces

  !> Per-pair terms of the variational equations with kernel gradients for
  !> the pairs of one particle a: the general loop of force_on_particle term
  !> by term, with the same operations in the same order, so the same bits.
  !> Branch-free, over explicit-shape arrays and with one array per output
  !> (no run-time alias checks), so that the compiler vectorises it.
  !> inv_h_b_power holds (1/h_b)^(D+1).  With `reconstructed`, the viscosity
  !> sees viscous_approach(k) (reconstructed_approaches) in place of v_ab.e_ab.
  !> Outputs per pair k:
  !>   force_x, force_y, force_z: X_b (term_a grad_a + term_b grad_b) e_ab (subtracted from acc_a),
  !>   heating: X_b term_a grad_a v_ab.e_ab, conduction: Price (2008) heating,
  !>   laplacian: the Brookshaw (1985) term, signal: the pair's signal speed.
  pure subroutine kernel_gradient_pair_terms(count, slot, flip, r, dx1, dx2, dx3, dfdq, dfdq_b, &
                                             inv_h_b_power, neighbour, va, grad_a_factor, &
                                             sigma, grad_h_factor_a, beta, rho_a, pressure_a, &
                                             sound_a, alpha_a, alpha_u_a, omega_a, u_a, &
                                             cond_signal, reconstructed, viscous_approach, &
                                             force_x, force_y, force_z, heating, conduction, &
                                             laplacian, signal, grad_mean, approach)
    integer, intent(in) :: count
    integer, intent(in) :: slot(*), flip(*)
    real(dp), intent(in) :: r(*), dx1(*), dx2(*), dx3(*), dfdq(*), dfdq_b(*), inv_h_b_power(*)
    real(dp), intent(in) :: neighbour(NPACKED, *), va(3)
    real(dp), intent(in) :: grad_a_factor, sigma, grad_h_factor_a, beta, rho_a, pressure_a
    real(dp), intent(in) :: sound_a, alpha_a, alpha_u_a, omega_a, u_a
    integer, intent(in) :: cond_signal     !< opt%cond_signal
    logical, intent(in) :: reconstructed
    real(dp), intent(in) :: viscous_approach(*)
    real(dp), intent(out) :: force_x(*), force_y(*), force_z(*), heating(*), conduction(*)
    real(dp), intent(out) :: laplacian(*), signal(*)
    real(dp), intent(out) :: grad_mean(*), approach(*)   !< scratch between the passes
    real(dp) :: inv_r, e1, e2, e3, vb1, vb2, vb3, vdotr, v_visc, grad_a, grad_b, q_a, q_b
    real(dp) :: term_a, term_b, pair_force, inv_rho_ab, vsig_u
    integer :: k, sb
    do k = 1, count
      sb = slot(k)
      inv_r = 1.0_dp/r(k)
      e1 = dx1(k)*inv_r
      e2 = dx2(k)*inv_r
      e3 = dx3(k)*inv_r
      ! A mirror image has flipped velocity components (a factor -1 is exact).
      vb1 = neighbour(P_VELOCITY, sb)*real(1 - 2*iand(flip(k), 1), dp)
      vb2 = neighbour(P_VELOCITY + 1, sb)*real(1 - iand(flip(k), 2), dp)
      vb3 = neighbour(P_VELOCITY + 2, sb)*real(1 - iand(flip(k), 4)/2, dp)
      ! dot_product(va - vb, e_ab), summed from zero as the intrinsic does.
      vdotr = ((0.0_dp + (va(1) - vb1)*e1) + (va(2) - vb2)*e2) + (va(3) - vb3)*e3
      grad_a = grad_a_factor*dfdq(k)
      grad_b = sigma*inv_h_b_power(k)*dfdq_b(k)
      v_visc = merge(viscous_approach(k), vdotr, reconstructed)
      ! Both viscous pressures are computed, then selected (approaching pairs).
      q_a = -0.5_dp*rho_a*(alpha_a*sound_a - beta*v_visc)*v_visc
      q_b = -0.5_dp*neighbour(P_RHO, sb)*(neighbour(P_ALPHA, sb)*neighbour(P_SOUND, sb) &
                                          - beta*v_visc)*v_visc
      q_a = merge(q_a, 0.0_dp, v_visc < 0.0_dp)
      q_b = merge(q_b, 0.0_dp, v_visc < 0.0_dp)
      term_a = (pressure_a + q_a)*grad_h_factor_a
      term_b = (neighbour(P_PRESSURE, sb) + q_b) &
               /(neighbour(P_OMEGA, sb)*neighbour(P_KAPPA, sb)**2)
      pair_force = neighbour(P_WEIGHT, sb)*(term_a*grad_a + term_b*grad_b)
      force_x(k) = pair_force*e1
      force_y(k) = pair_force*e2
      force_z(k) = pair_force*e3
      heating(k) = neighbour(P_WEIGHT, sb)*term_a*grad_a*vdotr
      grad_mean(k) = 0.5_dp*(grad_a/omega_a + grad_b/neighbour(P_OMEGA, sb))
      approach(k) = vdotr
    end do
    ! The dissipation terms in a second pass: in one loop with the above,
    ! gfortran 12 gives up vectorising.
    do k = 1, count
      sb = slot(k)
      inv_r = 1.0_dp/r(k)
      grad_a = grad_a_factor*dfdq(k)
      inv_rho_ab = 2.0_dp/(rho_a + neighbour(P_RHO, sb))
      vsig_u = conduction_signal(abs(pressure_a - neighbour(P_PRESSURE, sb)), inv_rho_ab, &
                                 0.5_dp*(sound_a + neighbour(P_SOUND, sb)), approach(k), &
                                 cond_signal)
      conduction(k) = neighbour(P_MASS, sb)*0.5_dp*(alpha_u_a + neighbour(P_ALPHA_U, sb)) &
                      *vsig_u*(u_a - neighbour(P_U, sb))*grad_mean(k)*inv_rho_ab
      laplacian(k) = 2.0_dp*neighbour(P_MASS, sb)/neighbour(P_RHO, sb) &
                     *(u_a - neighbour(P_U, sb))*grad_a*inv_r
      signal(k) = 0.5_dp*(sound_a + neighbour(P_SOUND, sb)) - min(approach(k), 0.0_dp)
    end do
  end subroutine kernel_gradient_pair_terms

  !> The approach speed the viscosity sees with the MAGMA2 reconstruction
  !> (Rosswog 2020, MNRAS 498, 4230), for the pairs of one particle a
  !> (velocity va, velocity gradient dvdx_a; the neighbours' gradients in
  !> cell order, gradient(:, slot), 3 x 3 column by column): v_ab.e_ab less
  !> half the sum of the two velocity slopes along the pair, van Leer
  !> limited.  It may weaken an approach, never create or strengthen one:
  !> where the slopes are not the pair's (gas leaving a mirror wall,
  !> separating from its images) it made separating pairs viscous, and
  !> q v_ab.e_ab > 0 cools (the 3D wall shock's cold trailing edge reached
  !> u < 0 in its first step).  So it is clipped to [v_ab.e_ab, 0]: the
  !> viscosity only heats.  Branch-free in scalars, so that the compiler
  !> vectorises it (a mirror image's tensor and velocity by exact sign
  !> factors, the products summed in index order); below 3D the tensors,
  !> velocities and separations are zero beyond ndim, and adding those zero
  !> terms changes no sum.
  pure subroutine reconstructed_approaches(count, slot, flip, r, dx1, dx2, dx3, neighbour, &
                                           gradient, va, dvdx_a, approach)
    integer, intent(in) :: count
    integer, intent(in) :: slot(*), flip(*)
    real(dp), intent(in) :: r(*), dx1(*), dx2(*), dx3(*), neighbour(NPACKED, *)
    real(dp), intent(in) :: gradient(9, *), va(3), dvdx_a(3, 3)
    real(dp), intent(out) :: approach(*)
    real(dp) :: inv_r, s1, s2, s3, e1, e2, e3, f1, f2, f3, vb1, vb2, vb3, vdotr
    real(dp) :: a11, a21, a31, a12, a22, a32, a13, a23, a33
    real(dp) :: g11, g21, g31, g12, g22, g32, g13, g23, g33
    real(dp) :: slope_a1, slope_a2, slope_a3, slope_b1, slope_b2, slope_b3
    real(dp) :: along_a, along_b, limiter, v_visc
    logical :: limited
    integer :: k, sb
    a11 = dvdx_a(1, 1); a21 = dvdx_a(2, 1); a31 = dvdx_a(3, 1)
    a12 = dvdx_a(1, 2); a22 = dvdx_a(2, 2); a32 = dvdx_a(3, 2)
    a13 = dvdx_a(1, 3); a23 = dvdx_a(2, 3); a33 = dvdx_a(3, 3)
    do k = 1, count
      sb = slot(k)
      inv_r = 1.0_dp/r(k)
      s1 = dx1(k)
      s2 = dx2(k)
      s3 = dx3(k)
      e1 = s1*inv_r
      e2 = s2*inv_r
      e3 = s3*inv_r
      f1 = real(1 - 2*iand(flip(k), 1), dp)
      f2 = real(1 - iand(flip(k), 2), dp)
      f3 = real(1 - iand(flip(k), 4)/2, dp)
      vb1 = neighbour(P_VELOCITY, sb)*f1
      vb2 = neighbour(P_VELOCITY + 1, sb)*f2
      vb3 = neighbour(P_VELOCITY + 2, sb)*f3
      vdotr = ((0.0_dp + (va(1) - vb1)*e1) + (va(2) - vb2)*e2) + (va(3) - vb3)*e3
      g11 = gradient(1, sb)*(f1*f1)
      g21 = gradient(2, sb)*(f2*f1)
      g31 = gradient(3, sb)*(f3*f1)
      g12 = gradient(4, sb)*(f1*f2)
      g22 = gradient(5, sb)*(f2*f2)
      g32 = gradient(6, sb)*(f3*f2)
      g13 = gradient(7, sb)*(f1*f3)
      g23 = gradient(8, sb)*(f2*f3)
      g33 = gradient(9, sb)*(f3*f3)
      slope_a1 = ((0.0_dp + a11*s1) + a12*s2) + a13*s3
      slope_a2 = ((0.0_dp + a21*s1) + a22*s2) + a23*s3
      slope_a3 = ((0.0_dp + a31*s1) + a32*s2) + a33*s3
      slope_b1 = ((0.0_dp + g11*s1) + g12*s2) + g13*s3
      slope_b2 = ((0.0_dp + g21*s1) + g22*s2) + g23*s3
      slope_b3 = ((0.0_dp + g31*s1) + g32*s2) + g33*s3
      along_a = ((0.0_dp + slope_a1*s1) + slope_a2*s2) + slope_a3*s3
      along_b = ((0.0_dp + slope_b1*s1) + slope_b2*s2) + slope_b3*s3
      ! The van Leer limiter 4 r / (1 + r)^2, r = along_a / along_b, of the
      ! limited pairs (along_a along_b > 0), written 4 ab / (a + b)^2.
      ! Vectorised, it is computed for every pair and then selected
      ! (-fno-trapping-math lets the compiler divide before it selects, and
      ! drop a selection that only guards the divisor of a discarded lane),
      ! so the divisor itself is non-zero in every lane: (a + b)^2 + tiny,
      ! which for a limited pair ((a + b)^2 >= 4ab > 0) is (a + b)^2 unless
      ! it is subnormal.
      limited = along_a*along_b > 0.0_dp
      limiter = merge(min(1.0_dp, 4.0_dp*(along_a*along_b)/((along_a + along_b)**2 &
                                                             + tiny(1.0_dp))), 0.0_dp, limited)
      v_visc = ((0.0_dp + (slope_a1 + slope_b1)*e1) + (slope_a2 + slope_b2)*e2) &
               + (slope_a3 + slope_b3)*e3
      v_visc = vdotr - 0.5_dp*limiter*v_visc
      approach(k) = min(0.0_dp, max(vdotr, v_visc))
    end do
  end subroutine reconstructed_approaches

  !> Signal speed of the conductivity for a pressure difference delta_p and
  !> an approach speed v_ab . e_ab: Price (2008) sqrt(delta_p / rho_ab), ours,
  !> delta_p / (rho_ab c_ab) (COND_SIGNAL_LINEAR), |v_ab . e_ab|
  !> (COND_SIGNAL_VELOCITY) or max(-v_ab . e_ab, 0) plus the linear one
  !> (COND_SIGNAL_APPROACH_LINEAR; see sph_config).
  pure elemental real(dp) function conduction_signal(delta_p, inv_rho_ab, sound_ab, approach, &
                                                     signal) result(vsig_u)
    real(dp), intent(in) :: delta_p, inv_rho_ab, sound_ab, approach
    integer, intent(in) :: signal
    select case (signal)
    case (COND_SIGNAL_LINEAR, COND_SIGNAL_APPROACH_LINEAR)
      vsig_u = delta_p*inv_rho_ab/max(sound_ab, tiny(1.0_dp))
      if (signal == COND_SIGNAL_APPROACH_LINEAR) vsig_u = vsig_u + max(-approach, 0.0_dp)
    case (COND_SIGNAL_VELOCITY)
      vsig_u = abs(approach)
    case default
      vsig_u = sqrt(delta_p*inv_rho_ab)
    end select
  end function conduction_signal

  !> A D x D tensor stored column by column, as seen from a mirror image:
  !> component (i, j) changes sign when exactly one of axes i, j is flipped.
  pure function image_tensor(ndim, values, flip) result(tensor)
    integer, intent(in) :: ndim, flip
    real(dp), intent(in) :: values(:)
    real(dp) :: tensor(3, 3)
    integer :: i, j
    tensor = 0.0_dp
    do j = 1, ndim
      do i = 1, ndim
        tensor(i, j) = values(i + (j - 1)*ndim)
        if (btest(flip, i - 1) .neqv. btest(flip, j - 1)) tensor(i, j) = -tensor(i, j)
      end do
    end do
  end function image_tensor
end module sph_hydro
