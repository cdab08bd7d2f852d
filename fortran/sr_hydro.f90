!> Special-relativistic SPH: rates of the canonical momentum and energy per
!> baryon (Rosswog 2010, J. Comput. Phys. 229, 8591, the equations with grad-h
!> terms; seed lecture, "Special-Relativistic SPH"), units c = 1:
!>   dS_a/dt = -sum_b nu_b [ P_a/(Omega_a N_a^2) grad_a W_ab(h_a)
!>                         + P_b/(Omega_b N_b^2) grad_a W_ab(h_b) ]
!>   deps_a/dt = -sum_b nu_b [ P_a/(Omega_a N_a^2) v_b . grad_a W_ab(h_a)
!>                           + P_b/(Omega_b N_b^2) v_a . grad_a W_ab(h_b) ]
!> with N the computing-frame baryon density and Omega its grad-h factor
!> (sph_density with the baryon numbers nu as masses).  Both sums are
!> antisymmetric in a <-> b, so sum nu S and sum nu eps are conserved to
!> round-off.
!>
!> Dissipation acts on the jump of the conservative variables (Chow &
!> Monaghan 1997; Rosswog 2010): for an approaching pair the
!> projected canonical momenta S*_k = gamma*_k w_k (v_k . e_ab), with
!> gamma*_k = 1/sqrt(1 - (v_k . e_ab)^2), give a viscous pressure
!>   Q_a = -1/2 N_a v_sig,a min(S*_a - S*_b, 0),
!>   v_sig,a = alpha_a c_a - beta w_ab,  w_ab = (v_a - v_b).e / (1 - (v_a.e)(v_b.e)),
!> with c the relativistic sound speed and w_ab the relativistic velocity of
!> b seen from a along e_ab (negative when approaching).  Q is added to P in
!> both equations above, so conservation is kept exactly, and it is written
!> in the grad-h form of the Newtonian core (sph_hydro, Price et al. 2018,
!> eqs. 40-41) so that for v, c << 1 it reduces to it: S* -> v.e, w_ab ->
!> v_ab.e, N -> rho.  The jump of S* scales with gamma, so the dissipation
!> grows with the momentum that has to be dissipated in ultra-relativistic
!> shocks.  This form (sr_dissipation = pressure, the default) was chosen so
!> that its Newtonian limit is the Newtonian core's, which tests/test_sr_core.py
!> checks to O(v^2).  sr_dissipation = jump uses instead the form of Chow &
!> Monaghan (1997) and Rosswog (2010), with kernel-averaged gradients:
!> K v_sig (S*_a - S*_b)/N_ab in the momentum and the jump of
!> eps* = gamma* w - P/(n gamma*) in the energy equation (in rates_of_particle;
!> K = alpha/2 and v_sig the larger lambda of the pair are our reading, as
!> the papers' text was not at hand).  Conductivity (alpha_u > 0)
!> moves the rest-frame internal energy down its jump through the energy
!> equation,
!>   deps_a/dt += sum_b nu_b alpha_u,ab v_sig,u (u_a - u_b) grad W_ab-bar / N_ab-bar,
!>   v_sig,u = min(1, sqrt(|P_a - P_b| / (N w)_ab-bar))
!> (Price 2008, eq. 28, with the relativistic inertia N w), antisymmetric
!> and so conservative too.
!>
!> Signal speed for the time step: the largest lab-frame characteristic
!> speed lambda = (v_e +- c)/(1 +- v_e c) of either particle along e_ab
!> (Rosswog 2010; Marti & Mueller 2003) plus the approach speed
!> -min(w_ab, 0).  Every loop is of gather type.
!>
!> For the switches of the Newtonian core (sph_step's update_switches) the
!> pass also returns the Brookshaw (1985) Laplacian of the rest-frame u,
!>   lap u_a = sum_b 2 nu_b / N_b (u_a - u_b) (dW_ab(h_a)/dr) / r_ab
!> (Price 2008's conductivity switch), and with the Cullen & Dehnen switch
!> their R_a = (1 / N_a) sum_b sign(div v_b) nu_b W_ab(h_a) (Cullen &
!> Dehnen 2010, eq. 17), both with the computing-frame N in place of rho.
!> And the rate of N with the same velocities,
!>   dN_a/dt = (1 / Omega_a) sum_b nu_b (v_a - v_b) . grad_a W_ab(h_a),
!> which the entropy variable of the GR core needs (sph_sr_step's force_pass).
module sph_sr_hydro
  use sph_kinds, only: dp
  use sph_config, only: sph_options_t, AV_SWITCH_CULLEN_DEHNEN, SR_DISSIPATION_JUMP
  use sph_kernels, only: kernel_support, kernel_normalisation, kernel_shape
  use sph_neighbours, only: cell_grid_t, neighbour_list_t, find_neighbours, reserve_list
  implicit none
  private

  public :: compute_sr_forces

contains

  !> Rates dS/dt, deps/dt of every particle that moves, its largest
  !> pairwise signal speed, the Laplacian of u, R_a of the switches and dN/dt.
  !> `lorentz` and `enthalpy` are gamma and w.
  subroutine compute_sr_forces(opt, grid, n, x, v, nu, u, h, density, omega, pressure, &
                               sound_speed, lorentz, enthalpy, alpha, alpha_u, divv, frozen, &
                               dsdt, depsdt, signal_speed, laplacian_u, sign_ratio, &
                               density_rate, active)
    type(sph_options_t), intent(in) :: opt
    type(cell_grid_t), intent(in) :: grid
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :), v(:, :), nu(:), u(:), h(:), density(:), omega(:)
    real(dp), intent(in) :: pressure(:), sound_speed(:), lorentz(:), enthalpy(:)
    real(dp), intent(in) :: alpha(:), alpha_u(:), divv(:)
    integer, intent(in) :: frozen(:)
    real(dp), intent(inout) :: dsdt(:, :), depsdt(:), signal_speed(:), laplacian_u(:)
    real(dp), intent(inout) :: sign_ratio(:), density_rate(:)
    !> With it, rates are computed for particles 1..active only; the others
    !> (a halo of copies owned by another process) are neighbours only.
    integer, intent(in), optional :: active
    logical :: need_ratio
    integer :: moved

    need_ratio = opt%av_switch == AV_SWITCH_CULLEN_DEHNEN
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
          dsdt(:, a) = 0.0_dp
          depsdt(a) = 0.0_dp
          signal_speed(a) = characteristic_speed(norm2(v(:, a)), sound_speed(a))
          laplacian_u(a) = 0.0_dp
          sign_ratio(a) = 0.0_dp
          density_rate(a) = 0.0_dp
          cycle
        end if
        call rates_of_particle(a, list)
      end do
      !$omp end do
    end subroutine force_worker

    subroutine rates_of_particle(a, list)
      integer, intent(in) :: a
      type(neighbour_list_t), intent(inout) :: list
      real(dp) :: support, sigma, pos(3), va(3), vb(3), e(3), ds_a(3), deps_a
      real(dp) :: r, fa, dfa, fb, dfb, grad_a, grad_b, term_a, term_b, q_a, q_b
      real(dp) :: ve_a, ve_b, approach, w_rel, jump, vsig_max, lambda_ab
      real(dp) :: grad_mean, n_mean, vsig_u, deps_cond, lap_u, ratio, w0, dw0
      real(dp) :: viscosity, grad_average, n_rate
      integer :: k, b, i, ndim
      logical :: jump_form

      ndim = opt%ndim
      support = kernel_support(opt%kernel)
      sigma = kernel_normalisation(opt%kernel, ndim)
      jump_form = opt%sr_dissipation == SR_DISSIPATION_JUMP
      pos = 0.0_dp
      pos(1:ndim) = x(1:ndim, a)
      va = 0.0_dp
      va(1:ndim) = v(1:ndim, a)

      call find_neighbours(grid, pos, 0.0_dp, a, list, h_self=h(a), support=support)

      ds_a = 0.0_dp
      deps_a = 0.0_dp
      deps_cond = 0.0_dp
      lap_u = 0.0_dp
      ratio = 0.0_dp
      n_rate = 0.0_dp
      if (need_ratio) then
        call kernel_shape(opt%kernel, ndim, 0.0_dp, w0, dw0)
        ratio = sign(1.0_dp, divv(a))*nu(a)*w0
      end if
      vsig_max = characteristic_speed(norm2(va(1:ndim)), sound_speed(a))
      do k = 1, list%count
        b = list%index(k)
        r = list%r(k)
        e = list%dx(k, :)/r                ! e_ab = (r_a - r_b) / |r_a - r_b|
        vb = 0.0_dp
        vb(1:ndim) = v(1:ndim, b)
        do i = 1, ndim
          if (btest(list%flip(k), i - 1)) vb(i) = -vb(i)
        end do
        call kernel_shape(opt%kernel, ndim, r/h(a), fa, dfa)
        call kernel_shape(opt%kernel, ndim, r/h(b), fb, dfb)
        grad_a = sigma*dfa/h(a)**(ndim + 1)   ! dW_ab(h_a)/dr
        grad_b = sigma*dfb/h(b)**(ndim + 1)

        ve_a = dot_product(va, e)
        ve_b = dot_product(vb, e)
        approach = ve_a - ve_b
        ! Relativistic velocity of b seen from a, along e_ab.
        w_rel = approach/(1.0_dp - ve_a*ve_b)
        lambda_ab = max(characteristic_speed(abs(ve_a), sound_speed(a)), &
                        characteristic_speed(abs(ve_b), sound_speed(b)))
        q_a = 0.0_dp
        q_b = 0.0_dp
        if (approach < 0.0_dp .and. jump_form) then
          ! Chow & Monaghan (1997), Rosswog (2010): with K = alpha_ab / 2 and
          ! v_sig = lambda_ab,
          !   dS_a/dt   -= sum_b nu_b Pi_ab grad_a W-bar,  Pi_ab = -K v_sig (S*_a - S*_b) / N-bar,
          !   deps_a/dt -= sum_b nu_b Omega_ab . grad_a W-bar,
          !                Omega_ab = -K v_sig (eps*_a - eps*_b) / N-bar e_ab,
          ! both antisymmetric in a <-> b (S* flips sign with e_ab, eps* does not).
          viscosity = 0.25_dp*(alpha(a) + alpha(b))*lambda_ab/(0.5_dp*(density(a) + density(b)))
          grad_average = 0.5_dp*(grad_a + grad_b)
          ds_a = ds_a + nu(b)*viscosity*(projected_momentum(ve_a, enthalpy(a)) &
                                         - projected_momentum(ve_b, enthalpy(b)))*grad_average*e
          deps_a = deps_a + nu(b)*viscosity &
                   *(projected_energy(ve_a, enthalpy(a), pressure(a), density(a)/lorentz(a)) &
                     - projected_energy(ve_b, enthalpy(b), pressure(b), density(b)/lorentz(b))) &
                   *grad_average
        else if (approach < 0.0_dp) then
          jump = min(projected_momentum(ve_a, enthalpy(a)) &
                     - projected_momentum(ve_b, enthalpy(b)), 0.0_dp)
          q_a = -0.5_dp*density(a)*(alpha(a)*sound_speed(a) - opt%beta*w_rel)*jump
          q_b = -0.5_dp*density(b)*(alpha(b)*sound_speed(b) - opt%beta*w_rel)*jump
        end if
        term_a = (pressure(a) + q_a)/(omega(a)*density(a)**2)
        term_b = (pressure(b) + q_b)/(omega(b)*density(b)**2)
        ds_a = ds_a - nu(b)*(term_a*grad_a + term_b*grad_b)*e
        deps_a = deps_a - nu(b)*(term_a*grad_a*ve_b + term_b*grad_b*ve_a)

        if (opt%alpha_u > 0.0_dp) then
          n_mean = 0.5_dp*(density(a) + density(b))
          vsig_u = min(1.0_dp, sqrt(abs(pressure(a) - pressure(b)) &
                                    /(0.5_dp*(density(a)*enthalpy(a) + density(b)*enthalpy(b)))))
          grad_mean = 0.5_dp*(grad_a/omega(a) + grad_b/omega(b))
          deps_cond = deps_cond + nu(b)*0.5_dp*(alpha_u(a) + alpha_u(b))*vsig_u &
                      *(u(a) - u(b))*grad_mean/n_mean
        end if

        lap_u = lap_u + 2.0_dp*nu(b)/density(b)*(u(a) - u(b))*grad_a/r
        n_rate = n_rate + nu(b)*approach*grad_a
        if (need_ratio) ratio = ratio + sign(1.0_dp, divv(b))*nu(b)*fa

        vsig_max = max(vsig_max, lambda_ab - min(w_rel, 0.0_dp))
      end do

      dsdt(1:ndim, a) = ds_a(1:ndim)
      depsdt(a) = deps_a + deps_cond
      signal_speed(a) = vsig_max
      laplacian_u(a) = lap_u
      sign_ratio(a) = ratio*sigma/h(a)**ndim/density(a)
      density_rate(a) = n_rate/omega(a)
    end subroutine rates_of_particle

  end subroutine compute_sr_forces

  !> S* = gamma* w v_e for the velocity component v_e along the pair.
  pure real(dp) function projected_momentum(v_e, enthalpy) result(s)
    real(dp), intent(in) :: v_e, enthalpy
    s = enthalpy*v_e/sqrt((1.0_dp - v_e)*(1.0_dp + v_e))
  end function projected_momentum

  !> eps* = gamma* w - P / (n gamma*): the canonical energy per baryon,
  !> eps = v.S + (1 + u)/gamma = gamma w - P / (n gamma), with the Lorentz factor
  !> of the velocity component along the pair (Chow & Monaghan 1997).
  pure real(dp) function projected_energy(v_e, enthalpy, pressure, rest_density) result(eps)
    real(dp), intent(in) :: v_e, enthalpy, pressure, rest_density
    real(dp) :: lorentz_e
    lorentz_e = 1.0_dp/sqrt((1.0_dp - v_e)*(1.0_dp + v_e))
    eps = lorentz_e*enthalpy - pressure/(rest_density*lorentz_e)
  end function projected_energy

  !> Largest |lambda| = (|v| + c)/(1 + |v| c) of sound signals in the lab frame.
  pure real(dp) function characteristic_speed(speed, c) result(lambda)
    real(dp), intent(in) :: speed, c
    lambda = (speed + c)/(1.0_dp + speed*c)
  end function characteristic_speed
end module sph_sr_hydro
