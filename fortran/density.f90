!> Density by kernel summation with the smoothing length tied to it,
!> h_a = eta (m_a / rho_a)^(1/D), solved per particle (seed lecture,
!> "Adaptive resolution"; Price & Monaghan 2007), and the grad-h factor
!>   Omega_a = 1 - (dh_a/drho_a) sum_b m_b dW_ab(h_a)/dh_a .
!>
!> Generalised volume elements (Saitoh & Makino 2013; Hopkins 2013; Rosswog
!> 2015): with per-particle weights X the same iteration solves
!>   kappa_a = sum_b X_b W_ab(h_a),  h_a = eta (X_a / kappa_a)^(1/D),
!> the volume is V_a = X_a / kappa_a and rho_a = m_a / V_a.  X = m gives back
!> the standard density (kappa = rho) bit for bit.
!>
!> The velocity gradient (divergence and shear, for the viscosity switches)
!> is computed in the same pass with the converged h, and, for matrix
!> gradients, the inverse C_a of the integral-approach tensor
!>   tau_a = sum_b V_b (r_b - r_a) (r_b - r_a)^T W_ab(h_a)
!> (Garcia-Senz et al. 2012, eq. 9; Rosswog 2015).  The neighbour volumes in
!> tau_a are taken as X_b / kappa_a, known in this pass (Rosswog uses
!> X_b / kappa_b): any positive weights make the estimate exact for linear
!> fields, and this spares a further neighbour pass.  The velocity gradient
!> itself is kept for the reconstruction in the viscous terms.
module sph_density
  use sph_kinds, only: dp
  use sph_errors, only: SPH_OK, SPH_ERR_CONVERGENCE, SPH_ERR_GEOMETRY, SPH_ERR_STATE, set_error
  use sph_config, only: sph_options_t, VOLUME_MASS, GRADIENT_MATRIX, uses_cullen_dehnen, &
                        RECONSTRUCTION_NONE
  use sph_kernels, only: kernel_support, kernel_normalisation, kernel_shape, &
                         kernel_shape_many
  use sph_neighbours, only: cell_grid_t, neighbour_list_t, find_neighbours, reserve_list
  use sph_softening, only: softened_shapes, softened_shapes_many
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  implicit none
  private

  public :: compute_density, invert_symmetric

  !> Margin by which neighbours are gathered beyond the current support, so
  !> that the iteration rarely has to search again.
  real(dp), parameter :: search_margin = 1.1_dp

  !> What the density loops read of a neighbour (v, X), one column per grid
  !> slot (cell order), so that a particle's neighbours lie close in memory.
  integer, parameter :: DATA_VELOCITY = 1, DATA_WEIGHT = 4, NDATA = 4
  real(dp), allocatable, save :: neighbour_data(:, :)

  !> Failure codes per particle (turned into one message afterwards).
  integer, parameter :: FAIL_NONE = 0, FAIL_CONVERGE = 1, FAIL_BOX = 2, FAIL_COINCIDENT = 3
  integer, parameter :: FAIL_MATRIX = 4

  !> det(tau) below this fraction of (trace/D)^D counts as singular.
  real(dp), parameter :: singular_fraction = 1.0e-12_dp

contains

  !> Solve h-rho for every particle that is not frozen; frozen particles keep
  !> the rho, h and Omega they were given (kappa = X rho / m; with matrix
  !> gradients their C is summed at their h).  `weight` is X (the mass for
  !> standard volumes); `matrix(:, a)` holds C_a column by column (D x D),
  !> set only for matrix gradients; `velocity_gradient(:, a)` holds dv^i/dx^j
  !> at i + (j - 1) D.
  subroutine compute_density(opt, grid, n, x, v, mass, weight, frozen, h, rho, omega, &
                             kappa, divv, shear2, matrix, velocity_gradient, failure, &
                             iterations, status, message, zeta_over_omega, active)
    type(sph_options_t), intent(in) :: opt
    type(cell_grid_t), intent(in) :: grid
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :), v(:, :), mass(:), weight(:)
    integer, intent(in) :: frozen(:)
    real(dp), intent(inout) :: h(:), rho(:), omega(:)
    real(dp), intent(out) :: kappa(:), divv(:), shear2(:), matrix(:, :)
    real(dp), intent(out) :: velocity_gradient(:, :)
    integer, intent(inout) :: failure(:)   !< work array of length n
    integer, intent(out) :: iterations     !< largest number of iterations used
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    !> With it: zeta_a / Omega_a of the kernel-softened self-gravity (Price &
    !> Monaghan 2007, eq. 26; see gravity_zeta), zero for frozen particles.
    real(dp), intent(out), optional :: zeta_over_omega(:)
    !> With it, only particles 1..active are solved; the others (a halo of
    !> copies owned by another process) are neighbours only and keep their values.
    integer, intent(in), optional :: active
    integer :: a, most_iterations, slot, b, axis, solved
    character(len=160) :: text
    real(dp) :: no_zeta(1)
    logical :: want_zeta

    status = SPH_OK
    message = ''
    most_iterations = 0
    ! Allocated once for the largest N seen (never inside the loops).
    if (allocated(neighbour_data)) then
      if (size(neighbour_data, 2) < n) deallocate (neighbour_data)
    end if
    if (.not. allocated(neighbour_data)) allocate (neighbour_data(NDATA, max(n, 1)))
    !$omp parallel do schedule(static) private(b, axis)
    do slot = 1, n
      b = grid%members(slot)
      neighbour_data(DATA_VELOCITY:DATA_VELOCITY + 2, slot) = 0.0_dp
      do axis = 1, opt%ndim
        neighbour_data(DATA_VELOCITY + axis - 1, slot) = v(axis, b)
      end do
      neighbour_data(DATA_WEIGHT, slot) = weight(b)
    end do
    !$omp end parallel do
    want_zeta = present(zeta_over_omega)
    solved = n
    if (present(active)) solved = active
    !$omp parallel default(shared) reduction(max:most_iterations)
    if (want_zeta) then
      call density_worker(opt, grid, n, solved, x, v, mass, weight, frozen, h, rho, omega, &
                          kappa, divv, shear2, matrix, velocity_gradient, failure, &
                          most_iterations, .true., zeta_over_omega)
    else
      call density_worker(opt, grid, n, solved, x, v, mass, weight, frozen, h, rho, omega, &
                          kappa, divv, shear2, matrix, velocity_gradient, failure, &
                          most_iterations, .false., no_zeta)
    end if
    !$omp end parallel
    iterations = most_iterations

    do a = 1, n
      if (failure(a) == FAIL_NONE) cycle
      select case (failure(a))
      case (FAIL_CONVERGE)
        write (text, '(a,i0,a,i0,a)') 'h-rho iteration did not converge for particle ', a, &
          ' in ', opt%h_max_iterations, ' iterations'
        call set_error(status, message, SPH_ERR_CONVERGENCE, trim(text))
      case (FAIL_BOX)
        write (text, '(a,i0,a)') 'smoothing length of particle ', a, &
          ' grew beyond half the periodic or walled box'
        call set_error(status, message, SPH_ERR_GEOMETRY, trim(text))
      case (FAIL_MATRIX)
        write (text, '(a,i0,a)') 'gradient matrix of particle ', a, &
          ' is singular (its neighbours do not span the dimensions)'
        call set_error(status, message, SPH_ERR_GEOMETRY, trim(text))
      case default
        write (text, '(a,i0,a)') 'particle ', a, &
          ' coincides with another particle (zero separation)'
        call set_error(status, message, SPH_ERR_STATE, trim(text))
      end select
      return
    end do
  end subroutine compute_density

  subroutine density_worker(opt, grid, n, solved, x, v, mass, weight, frozen, h, rho, omega, &
                            kappa, divv, shear2, matrix, velocity_gradient, failure, &
                            most_iterations, want_zeta, zeta_over_omega)
    type(sph_options_t), intent(in) :: opt
    type(cell_grid_t), intent(in) :: grid
    integer, intent(in) :: n
    integer, intent(in) :: solved   !< particles 1..solved are solved, the rest are neighbours
    real(dp), intent(in) :: x(:, :), v(:, :), mass(:), weight(:)
    integer, intent(in) :: frozen(:)
    real(dp), intent(inout) :: h(:), rho(:), omega(:)
    real(dp), intent(out) :: kappa(:), divv(:), shear2(:)
    real(dp), intent(out), target :: matrix(:, :), velocity_gradient(:, :)
    integer, intent(inout) :: failure(:)
    integer, intent(inout) :: most_iterations
    logical, intent(in) :: want_zeta        !< zeta_over_omega(a) for every a (else unused)
    real(dp), intent(inout) :: zeta_over_omega(:)
    type(neighbour_list_t) :: list
    integer :: a, visit, used
    logical :: keep_matrix, keep_gradient
    ! Where the caller keeps no per-particle C or velocity gradient (a single
    ! column: the options do not use them) they go to this scratch.
    real(dp), target :: scratch_matrix(9), scratch_gradient(9)
    real(dp), pointer :: matrix_a(:), gradient_a(:)

    keep_matrix = size(matrix, 2) >= n
    keep_gradient = size(velocity_gradient, 2) >= n
    call reserve_list(list, 256)
    ! Consecutive queries visit the same cells (grid%visit).
    !$omp do schedule(dynamic, 32)
    do visit = 1, n
      a = grid%visit(visit)
      failure(a) = FAIL_NONE
      if (a > solved) cycle
      if (want_zeta) zeta_over_omega(a) = 0.0_dp
      if (frozen(a) /= 0) then
        divv(a) = 0.0_dp
        shear2(a) = 0.0_dp
        if (keep_gradient) velocity_gradient(:, a) = 0.0_dp
        if (opt%volume == VOLUME_MASS) then
          kappa(a) = rho(a)
        else
          kappa(a) = weight(a)*rho(a)/mass(a)
        end if
        if (opt%gradient == GRADIENT_MATRIX) &
          call frozen_matrix(opt, grid, x, weight, a, list, h(a), matrix(:, a), failure(a))
        cycle
      end if
      if (keep_matrix) then
        matrix_a => matrix(:, a)
      else
        matrix_a => scratch_matrix(1:size(matrix, 1))
      end if
      if (keep_gradient) then
        gradient_a => velocity_gradient(:, a)
      else
        gradient_a => scratch_gradient(1:size(velocity_gradient, 1))
      end if
      call solve_particle(opt, grid, x, v, mass, weight, a, list, h(a), rho(a), omega(a), &
                          kappa(a), divv(a), shear2(a), matrix_a, gradient_a, failure(a), used)
      most_iterations = max(most_iterations, used)
      if (want_zeta .and. failure(a) == FAIL_NONE) &
        zeta_over_omega(a) = gravity_zeta(opt, mass(a), h(a), rho(a), omega(a), list)
    end do
    !$omp end do
  end subroutine density_worker

  !> zeta_a / Omega_a of the kernel-softened self-gravity (Price & Monaghan
  !> 2007, eq. 26) at the converged h, from the density search's list:
  !>   zeta_a = (dh_a / drho_a) sum_b m_b d phi(r_ab, h_a) / dh_a
  !>          = (1 / (3 rho_a h_a)) sum_b m_b (phi~(q) + q phi~'(q)),
  !> with dh/drho = -h / (3 rho) and d phi / dh = -(phi~ + q phi~') / h^2
  !> (sph_softening); the particle itself (q = 0) is included, as in its
  !> softened potential.  Three dimensions, standard volumes (X = m).
  real(dp) function gravity_zeta(opt, mass_a, h_a, rho_a, omega_a, list) result(zeta)
    type(sph_options_t), intent(in) :: opt
    real(dp), intent(in) :: mass_a, h_a, rho_a, omega_a
    type(neighbour_list_t), intent(inout) :: list
    real(dp) :: inv_h, total, phi0, force0, support
    integer :: k
    support = kernel_support(opt%kernel)
    call softened_shapes(opt%kernel, 0.0_dp, phi0, force0)
    inv_h = 1.0_dp/h_a
    ! The list reaches beyond the support, where phi~ + q phi~' = 0.
    do k = 1, list%count
      list%q(k) = min(list%r(k)*inv_h, support)
    end do
    call softened_shapes_many(opt%kernel, list%count, list%q, list%f_b, list%dfdq_b)
    total = mass_a*phi0
    do k = 1, list%count
      if (list%q(k) < support) total = total + neighbour_data(DATA_WEIGHT, list%slot(k)) &
                                               *(list%f_b(k) + list%q(k)*list%dfdq_b(k))
    end do
    zeta = total*inv_h/(3.0_dp*rho_a*omega_a)
  end function gravity_zeta

  !> Newton-Raphson on f(h) = rho_sum(h) - m (eta/h)^D with a bisection
  !> safeguard: every evaluation narrows a bracket [h_low, h_high] around
  !> the root, and a Newton step that leaves the bracket is replaced by
  !> bisection (or by doubling / halving while one side is still open).
  subroutine solve_particle(opt, grid, x, v, mass, weight, a, list, h, rho, omega, kappa, &
                            divv, shear2, matrix, dvdx, failure, used)
    type(sph_options_t), intent(in) :: opt
    type(cell_grid_t), intent(in) :: grid
    real(dp), intent(in) :: x(:, :), v(:, :), mass(:), weight(:)
    integer, intent(in) :: a
    type(neighbour_list_t), intent(inout) :: list
    real(dp), intent(inout) :: h, rho, omega
    real(dp), intent(out) :: kappa, divv, shear2, matrix(:), dvdx(:)
    integer, intent(out) :: failure, used
    real(dp) :: support, sigma, h_search, h_low, h_high, h_new, pos(3)
    real(dp) :: rho_sum, dwdh_sum, rho_h, f, dfdh, radius_limit, h_cap
    real(dp) :: inverse(3, 3)
    integer :: iteration, ndim, axis
    logical :: converged, invertible

    ndim = opt%ndim
    support = kernel_support(opt%kernel)
    sigma = kernel_normalisation(opt%kernel, ndim)
    failure = FAIL_NONE
    divv = 0.0_dp
    shear2 = 0.0_dp
    dvdx = 0.0_dp
    pos = 0.0_dp
    pos(1:ndim) = x(1:ndim, a)

    ! The support may not exceed half a periodic or walled box.
    radius_limit = huge(1.0_dp)
    do axis = 1, ndim
      if (grid%periodic(axis) .or. grid%mirror(axis)) &
        radius_limit = min(radius_limit, 0.5_dp*grid%box_length(axis)*(1.0_dp - 1.0e-12_dp))
    end do

    h_cap = radius_limit/support
    if (h > h_cap) then
      failure = FAIL_BOX
      used = 0
      return
    end if
    h_search = min(search_margin*h, h_cap)
    call find_neighbours(grid, pos, support*h_search, a, list)
    if (any(list%r(1:list%count) <= 0.0_dp .and. list%flip(1:list%count) == 0)) then
      failure = FAIL_COINCIDENT
      used = 0
      return
    end if

    h_low = 0.0_dp
    h_high = huge(1.0_dp)
    converged = .false.
    do iteration = 1, opt%h_max_iterations
      used = iteration
      if (h > h_search) then
        h_search = min(search_margin*h, h_cap)
        call find_neighbours(grid, pos, support*h_search, a, list)
      end if
      call density_sums(h, rho_sum, dwdh_sum)
      rho_h = weight(a)*(opt%eta/h)**ndim
      f = rho_sum - rho_h
      dfdh = dwdh_sum + ndim*rho_h/h
      if (f < 0.0_dp) then
        h_low = h
        if (h >= h_cap) then
          ! The root lies beyond what the box allows.
          failure = FAIL_BOX
          return
        end if
      else
        h_high = h
      end if
      h_new = -1.0_dp
      if (dfdh > 0.0_dp) then
        h_new = h - f/dfdh
        ! Converged when the Newton correction is below the tolerance (test
        ! before the bracket: at the root h_new may equal a bracket end).
        if (abs(h_new - h) < opt%h_tolerance*h) then
          converged = .true.
          exit
        end if
      end if
      if (.not. (h_new > h_low .and. h_new < h_high)) then
        if (h_high < huge(1.0_dp)) then
          h_new = 0.5_dp*(h_low + h_high)
        else
          h_new = 2.0_dp*h
        end if
      end if
      h_new = min(h_new, h_cap)
      if (abs(h_new - h) < opt%h_tolerance*h) then
        converged = .true.
        exit
      end if
      h = h_new
    end do
    if (.not. converged .or. .not. ieee_is_finite(rho_sum)) then
      failure = FAIL_CONVERGE
      return
    end if

    kappa = rho_sum
    if (opt%volume == VOLUME_MASS) then
      rho = rho_sum
    else
      rho = mass(a)*rho_sum/weight(a)
    end if
    ! dh/dkappa = -h / (D kappa) for h = eta (X/kappa)^(1/D).
    omega = 1.0_dp + h/(ndim*kappa)*dwdh_sum
    if (opt%gradient == GRADIENT_MATRIX) then
      call tensor_inverse(opt, weight, list, h, inverse, invertible)
      if (.not. invertible) then
        failure = FAIL_MATRIX
        return
      end if
      ! C_a = tau_a^-1 with volumes X_b / kappa_a.
      matrix(1:ndim*ndim) = kappa*reshape(inverse(1:ndim, 1:ndim), [ndim*ndim])
      call velocity_gradient(h, kappa, omega, .true., inverse, divv, shear2)
    else if (uses_cullen_dehnen(opt) &
             .or. opt%reconstruction /= RECONSTRUCTION_NONE) then
      inverse = 0.0_dp
      call velocity_gradient(h, kappa, omega, .false., inverse, divv, shear2)
    else
      ! Only div v is used (h prediction, Morris & Monaghan switch).
      call velocity_divergence(h, kappa, omega, divv)
    end if

  contains

    !> kappa(h) = sum_b X_b W_ab(h) and sum_b X_b dW_ab/dh, self term included;
    !> dW/dh = -sigma h^-(D+1) (D f + q df/dq).
    subroutine density_sums(hh, rho_out, dwdh_out)
      real(dp), intent(in) :: hh
      real(dp), intent(out) :: rho_out, dwdh_out
      real(dp) :: inv_h, fw, dfw, x_b, sum_f, sum_dh
      integer :: k
      inv_h = 1.0_dp/hh
      call kernel_shape(opt%kernel, ndim, 0.0_dp, fw, dfw)
      sum_f = weight(a)*fw
      sum_dh = -weight(a)*ndim*fw
      ! The list reaches beyond the support: there f = df/dq = 0 adds nothing.
      ! list%f, list%dfdq at the last h evaluated serve the velocity gradient.
      do k = 1, list%count
        list%q(k) = list%r(k)*inv_h
      end do
      call kernel_shape_many(opt%kernel, ndim, list%count, list%q, list%f, list%dfdq)
      do k = 1, list%count
        x_b = neighbour_data(DATA_WEIGHT, list%slot(k))
        sum_f = sum_f + x_b*list%f(k)
        sum_dh = sum_dh - x_b*(ndim*list%f(k) + list%q(k)*list%dfdq(k))
      end do
      rho_out = sigma*inv_h**ndim*sum_f
      dwdh_out = sigma*inv_h**(ndim + 1)*sum_dh
    end subroutine density_sums

    !> The velocity gradient, for the switches and the reconstruction.
    !> Kernel estimate:
    !>   (dv^i/dx^j)_a = (1 / (Omega_a kappa_a)) sum_b X_b (v_b - v_a)^i d_j W_ab(h_a);
    !> matrix estimate (Garcia-Senz et al. 2012, eq. 11), with t_inverse = T^-1,
    !> T = sum_b X_b (r_b - r_a)(r_b - r_a)^T W_ab, the volume factor cancelling:
    !>   (dv^i/dx^j)_a = sum_b X_b (v_b - v_a)^i [T^-1 (r_b - r_a)]_j W_ab.
    subroutine velocity_gradient(hh, kappa_a, omega_a, use_matrix, t_inverse, div_out, &
                                 shear_out)
      real(dp), intent(in) :: hh, kappa_a, omega_a, t_inverse(3, 3)
      logical, intent(in) :: use_matrix
      real(dp), intent(out) :: div_out, shear_out
      real(dp) :: gradient(3, 3), vb(3), dv(3), direction(3), inv_h, reach, r, fw, dfw
      real(dp) :: coeff, w_norm
      integer :: k, b, i, j
      gradient = 0.0_dp
      inv_h = 1.0_dp/hh
      ! T holds W = sigma h^-D f; the matrix sum must too.
      w_norm = sigma*inv_h**ndim
      reach = support*hh
      direction = 0.0_dp
      dv = 0.0_dp
      ! f and df/dq at h are those of the last density_sums, at this h.
      do k = 1, list%count
        r = list%r(k)
        if (r >= reach) cycle
        b = list%slot(k)
        fw = list%f(k)
        dfw = list%dfdq(k)
        ! v_b - v_a, zero beyond ndim (a mirror image has flipped components).
        do i = 1, ndim
          vb(i) = neighbour_data(DATA_VELOCITY + i - 1, b)
          if (btest(list%flip(k), i - 1)) vb(i) = -vb(i)
          dv(i) = vb(i) - v(i, a)
        end do
        if (use_matrix) then
          ! list%dx = r_a - r_b
          direction(1:ndim) = -matmul(t_inverse(1:ndim, 1:ndim), list%dx(k, 1:ndim))
          coeff = neighbour_data(DATA_WEIGHT, b)*fw*w_norm
        else
          ! d_j W = (dW/dr) dx_j / r, dW/dr = sigma h^-(D+1) df/dq
          direction = list%dx(k, :)
          coeff = neighbour_data(DATA_WEIGHT, b)*dfw/r
        end if
        ! All 3 x 3 (fixed bounds unroll); entries beyond ndim stay zero.
        do j = 1, 3
          do i = 1, 3
            gradient(i, j) = gradient(i, j) + coeff*dv(i)*direction(j)
          end do
        end do
      end do
      if (.not. use_matrix) gradient = gradient*sigma*inv_h**(ndim + 1)/(omega_a*kappa_a)
      dvdx(1:ndim*ndim) = reshape(gradient(1:ndim, 1:ndim), [ndim*ndim])
      call divergence_and_shear(ndim, gradient, div_out, shear_out)
    end subroutine velocity_gradient

    !> The trace of the kernel estimate of velocity_gradient alone:
    !>   (div v)_a = (1 / (Omega_a kappa_a)) sum_b X_b (v_b - v_a) . grad_a W_ab(h_a).
    subroutine velocity_divergence(hh, kappa_a, omega_a, div_out)
      real(dp), intent(in) :: hh, kappa_a, omega_a
      real(dp), intent(out) :: div_out
      real(dp) :: inv_h, reach, va(3)
      integer :: k
      inv_h = 1.0_dp/hh
      reach = support*hh
      va = 0.0_dp
      va(1:ndim) = v(1:ndim, a)
      call divergence_terms(list%count, list%slot, list%flip, list%r, list%dx(:, 1), &
                            list%dx(:, 2), list%dx(:, 3), list%dfdq, neighbour_data, va, reach, &
                            list%pair_terms(:, 1))
      div_out = 0.0_dp
      do k = 1, list%count
        div_out = div_out + list%pair_terms(k, 1)
      end do
      div_out = div_out*sigma*inv_h**(ndim + 1)/(omega_a*kappa_a)
    end subroutine velocity_divergence

  end subroutine solve_particle

  !> The terms of velocity_divergence, X_b (df/dq / r) (v_b - v_a).(r_a - r_b)
  !> (zero beyond the support), with the operations in the same order as a
  !> sum over the ndim components from zero (the padding adds exact zeros);
  !> branch-free over explicit-shape arrays, so that the compiler vectorises it.
  pure subroutine divergence_terms(count, slot, flip, r, dx1, dx2, dx3, dfdq, neighbour, va, &
                                   reach, terms)
    integer, intent(in) :: count, slot(*), flip(*)
    real(dp), intent(in) :: r(*), dx1(*), dx2(*), dx3(*), dfdq(*), neighbour(NDATA, *)
    real(dp), intent(in) :: va(3), reach
    real(dp), intent(out) :: terms(*)
    real(dp) :: vb1, vb2, vb3, projection, term
    integer :: k, sb
    do k = 1, count
      sb = slot(k)
      ! A mirror image has flipped velocity components (a factor -1 is exact).
      vb1 = neighbour(DATA_VELOCITY, sb)*real(1 - 2*iand(flip(k), 1), dp)
      vb2 = neighbour(DATA_VELOCITY + 1, sb)*real(1 - iand(flip(k), 2), dp)
      vb3 = neighbour(DATA_VELOCITY + 2, sb)*real(1 - iand(flip(k), 4)/2, dp)
      projection = ((0.0_dp + (vb1 - va(1))*dx1(k)) + (vb2 - va(2))*dx2(k)) &
                   + (vb3 - va(3))*dx3(k)
      term = neighbour(DATA_WEIGHT, sb)*dfdq(k)/r(k)*projection
      terms(k) = merge(term, 0.0_dp, r(k) < reach)
    end do
  end subroutine divergence_terms

  !> For a frozen particle: C_a at its given h, with volumes X_b / kappa_a.
  subroutine frozen_matrix(opt, grid, x, weight, a, list, h, matrix, failure)
    type(sph_options_t), intent(in) :: opt
    type(cell_grid_t), intent(in) :: grid
    real(dp), intent(in) :: x(:, :), weight(:), h
    integer, intent(in) :: a
    type(neighbour_list_t), intent(inout) :: list
    real(dp), intent(out) :: matrix(:)
    integer, intent(out) :: failure
    real(dp) :: pos(3), inverse(3, 3), fw, dfw, kappa_sum, sigma
    integer :: ndim, k
    logical :: invertible
    ndim = opt%ndim
    sigma = kernel_normalisation(opt%kernel, ndim)
    pos = 0.0_dp
    pos(1:ndim) = x(1:ndim, a)
    call find_neighbours(grid, pos, kernel_support(opt%kernel)*h, a, list)
    call kernel_shape(opt%kernel, ndim, 0.0_dp, fw, dfw)
    kappa_sum = weight(a)*fw
    do k = 1, list%count
      call kernel_shape(opt%kernel, ndim, list%r(k)/h, fw, dfw)
      kappa_sum = kappa_sum + weight(list%index(k))*fw
    end do
    kappa_sum = sigma*kappa_sum/h**ndim
    call tensor_inverse(opt, weight, list, h, inverse, invertible)
    if (.not. invertible) then
      failure = FAIL_MATRIX
      return
    end if
    matrix(1:ndim*ndim) = kappa_sum*reshape(inverse(1:ndim, 1:ndim), [ndim*ndim])
  end subroutine frozen_matrix

  !> T^-1 for T = sum_b X_b (r_b - r_a)(r_b - r_a)^T W_ab(h) over the list.
  subroutine tensor_inverse(opt, weight, list, h, inverse, invertible)
    type(sph_options_t), intent(in) :: opt
    real(dp), intent(in) :: weight(:), h
    type(neighbour_list_t), intent(in) :: list
    real(dp), intent(out) :: inverse(3, 3)
    logical, intent(out) :: invertible
    real(dp) :: tensor(3, 3), fw, dfw, coeff, sigma, reach
    integer :: ndim, k, i, j
    ndim = opt%ndim
    sigma = kernel_normalisation(opt%kernel, ndim)
    reach = kernel_support(opt%kernel)*h
    tensor = 0.0_dp
    do k = 1, list%count
      if (list%r(k) >= reach) cycle
      call kernel_shape(opt%kernel, ndim, list%r(k)/h, fw, dfw)
      coeff = weight(list%index(k))*fw
      do j = 1, ndim
        do i = 1, ndim
          tensor(i, j) = tensor(i, j) + coeff*list%dx(k, i)*list%dx(k, j)
        end do
      end do
    end do
    tensor = tensor*sigma/h**ndim
    call invert_symmetric(ndim, tensor, inverse, invertible)
  end subroutine tensor_inverse

  !> Inverse of a symmetric positive D x D matrix by cofactors; `invertible`
  !> is false when det is below singular_fraction (trace/D)^D.
  pure subroutine invert_symmetric(ndim, t, inverse, invertible)
    integer, intent(in) :: ndim
    real(dp), intent(in) :: t(3, 3)
    real(dp), intent(out) :: inverse(3, 3)
    logical, intent(out) :: invertible
    real(dp) :: det, scale
    integer :: i
    inverse = 0.0_dp
    select case (ndim)
    case (1)
      det = t(1, 1)
    case (2)
      det = t(1, 1)*t(2, 2) - t(1, 2)*t(2, 1)
    case default
      det = t(1, 1)*(t(2, 2)*t(3, 3) - t(2, 3)*t(3, 2)) &
            - t(1, 2)*(t(2, 1)*t(3, 3) - t(2, 3)*t(3, 1)) &
            + t(1, 3)*(t(2, 1)*t(3, 2) - t(2, 2)*t(3, 1))
    end select
    scale = 0.0_dp
    do i = 1, ndim
      scale = scale + t(i, i)
    end do
    scale = (scale/ndim)**ndim
    invertible = det > singular_fraction*scale .and. scale > 0.0_dp
    if (.not. invertible) return
    select case (ndim)
    case (1)
      inverse(1, 1) = 1.0_dp/det
    case (2)
      inverse(1, 1) = t(2, 2)/det
      inverse(2, 2) = t(1, 1)/det
      inverse(1, 2) = -t(1, 2)/det
      inverse(2, 1) = -t(2, 1)/det
    case default
      inverse(1, 1) = (t(2, 2)*t(3, 3) - t(2, 3)*t(3, 2))/det
      inverse(1, 2) = (t(1, 3)*t(3, 2) - t(1, 2)*t(3, 3))/det
      inverse(1, 3) = (t(1, 2)*t(2, 3) - t(1, 3)*t(2, 2))/det
      inverse(2, 1) = (t(2, 3)*t(3, 1) - t(2, 1)*t(3, 3))/det
      inverse(2, 2) = (t(1, 1)*t(3, 3) - t(1, 3)*t(3, 1))/det
      inverse(2, 3) = (t(1, 3)*t(2, 1) - t(1, 1)*t(2, 3))/det
      inverse(3, 1) = (t(2, 1)*t(3, 2) - t(2, 2)*t(3, 1))/det
      inverse(3, 2) = (t(1, 2)*t(3, 1) - t(1, 1)*t(3, 2))/det
      inverse(3, 3) = (t(1, 1)*t(2, 2) - t(1, 2)*t(2, 1))/det
    end select
  end subroutine invert_symmetric

  !> Divergence and |traceless symmetric part|^2 of a velocity gradient.
  pure subroutine divergence_and_shear(ndim, gradient, div_out, shear_out)
    integer, intent(in) :: ndim
    real(dp), intent(in) :: gradient(3, 3)
    real(dp), intent(out) :: div_out, shear_out
    real(dp) :: strain(3, 3)
    integer :: i
    div_out = 0.0_dp
    do i = 1, ndim
      div_out = div_out + gradient(i, i)
    end do
    strain = 0.5_dp*(gradient + transpose(gradient))
    do i = 1, ndim
      strain(i, i) = strain(i, i) - div_out/ndim
    end do
    shear_out = sum(strain(1:ndim, 1:ndim)**2)
  end subroutine divergence_and_shear
end module sph_density
