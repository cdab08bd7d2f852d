!> Morton (Z-curve) order of particle positions, for cache locality:
!> positions quantised over their bounding box to 2^bits cells per axis,
!> the bits interleaved into one key, the keys sorted stably.  The core's
!> results do not depend on the particles' order in memory (each cell lists
!> its members by position, neighbours.f90), so putting the particles in
!> this order changes no result.  sphcore does it every `reorder_every`
!> steps, and Simulation.reorder (through api.f90) on request.
module sph_ordering
  use sph_kinds, only: dp, i8
  implicit none
  private

  public :: morton_order, morton_keys_in, merge_sort

contains

  !> order(k): the particle stored k-th in Morton order of x(1:ndim, :).
  subroutine morton_order(ndim, n, x, order)
    integer, intent(in) :: ndim, n
    real(dp), intent(in) :: x(:, :)
    integer, intent(out) :: order(:)
    integer(i8), allocatable :: keys(:)
    integer :: a

    allocate (keys(n))
    call morton_keys(ndim, n, x, keys)
    order(1:n) = [(a, a=1, n)]
    call merge_sort(n, keys, order)
  end subroutine morton_order

  !> Keys over the bounding box of the positions themselves.
  pure subroutine morton_keys(ndim, n, x, keys)
    integer, intent(in) :: ndim, n
    real(dp), intent(in) :: x(:, :)
    integer(i8), intent(out) :: keys(:)
    real(dp) :: lower(3), extent(3)
    integer :: axis

    lower = 0.0_dp
    extent = 1.0_dp
    do axis = 1, ndim
      lower(axis) = minval(x(axis, 1:n))
      extent(axis) = max(maxval(x(axis, 1:n)) - lower(axis), tiny(1.0_dp))
    end do
    call morton_keys_in(ndim, n, x, lower, extent, keys)
  end subroutine morton_keys

  !> Keys over the box lower .. lower + extent (positions outside it take
  !> the key of the nearest face).  Bit b of axis k goes to bit
  !> ndim*b + k - 1 of the key (52, 31 or 21 bits per axis in 1, 2 or 3
  !> dimensions: at most 63 bits).
  pure subroutine morton_keys_in(ndim, n, x, lower, extent, keys)
    integer, intent(in) :: ndim, n
    real(dp), intent(in) :: x(:, :), lower(3), extent(3)
    integer(i8), intent(out) :: keys(:)
    integer, parameter :: bits(3) = [52, 31, 21]
    real(dp) :: cells
    integer(i8) :: quantised
    integer :: a, axis

    cells = 2.0_dp**bits(ndim)
    do a = 1, n
      keys(a) = 0_i8
      do axis = 1, ndim
        quantised = int(max(0.0_dp, min((x(axis, a) - lower(axis))/extent(axis)*cells, &
                                         cells - 1.0_dp)), i8)
        keys(a) = ior(keys(a), ishft(spread_bits(ndim, quantised), axis - 1))
      end do
    end do
  end subroutine morton_keys_in

  !> The bits b of `value` moved to bits ndim*b (the gaps between them zero),
  !> by the usual masks and shifts ("bit interleaving by magic numbers").
  pure elemental integer(i8) function spread_bits(ndim, value) result(spread)
    integer, intent(in) :: ndim
    integer(i8), intent(in) :: value
    spread = value
    select case (ndim)
    case (2)
      spread = iand(spread, int(z'7FFFFFFF', i8))
      spread = iand(ior(spread, ishft(spread, 16)), int(z'0000FFFF0000FFFF', i8))
      spread = iand(ior(spread, ishft(spread, 8)), int(z'00FF00FF00FF00FF', i8))
      spread = iand(ior(spread, ishft(spread, 4)), int(z'0F0F0F0F0F0F0F0F', i8))
      spread = iand(ior(spread, ishft(spread, 2)), int(z'3333333333333333', i8))
      spread = iand(ior(spread, ishft(spread, 1)), int(z'5555555555555555', i8))
    case (3)
      spread = iand(spread, int(z'1FFFFF', i8))
      spread = iand(ior(spread, ishft(spread, 32)), int(z'001F00000000FFFF', i8))
      spread = iand(ior(spread, ishft(spread, 16)), int(z'001F0000FF0000FF', i8))
      spread = iand(ior(spread, ishft(spread, 8)), int(z'100F00F00F00F00F', i8))
      spread = iand(ior(spread, ishft(spread, 4)), int(z'10C30C30C30C30C3', i8))
      spread = iand(ior(spread, ishft(spread, 2)), int(z'1249249249249249', i8))
    end select
  end function spread_bits

  !> Stable bottom-up merge sort of order(1:n) by keys(order(:)).
  subroutine merge_sort(n, keys, order)
    integer, intent(in) :: n
    integer(i8), intent(in) :: keys(:)
    integer, intent(inout) :: order(:)
    integer, allocatable :: buffer(:)
    integer :: width, first, middle, last, left, right, k

    allocate (buffer(n))
    width = 1
    do while (width < n)
      do first = 1, n, 2*width
        middle = min(first + width, n + 1)
        last = min(first + 2*width, n + 1)
        left = first
        right = middle
        do k = first, last - 1
          ! Take from the left run on equal keys: that keeps the sort stable.
          if (left < middle .and. (right >= last .or. keys(order(min(left, n))) <= &
                                   keys(order(min(right, n))))) then
            buffer(k) = order(left)
            left = left + 1
          else
            buffer(k) = order(right)
            right = right + 1
          end if
        end do
      end do
      order(1:n) = buffer(1:n)
      width = 2*width
    end do
  end subroutine merge_sort
end module sph_ordering
