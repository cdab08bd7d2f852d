!> Exact sums of doubles, independent of the order of the terms.
!>
!> A sum taken in floating point depends on the order of its terms, so a
!> total over particles would change bits with the number of threads or MPI
!> ranks that share them out.  Here every term is added exactly into a
!> fixed-point accumulator wide enough for any double (a "superaccumulator",
!> Kulisch & Miranker 1981; Neal 2015, arXiv:1505.05571): 68 signed digits
!> of base 2^32 holding the sum times 2^1074, the smallest subnormal's
!> reciprocal.  Integer additions are exact and commute, so partial sums
!> taken in any grouping (threads, ranks) and merged give the same digits,
!> and `exact_value` rounds them to one double in one fixed way.
module sph_exact_sum
  use sph_kinds, only: dp, i8
  implicit none
  private

  !> Digits of base 2^32; digit k weighs 2^(32 k - 1074).
  integer, parameter, public :: EXACT_DIGITS = 68
  !> The bits of one digit.
  integer(i8), parameter :: DIGIT_MASK = int(z'FFFFFFFF', i8)
  !> Each term adds less than 2^33 to a digit: carries are propagated after
  !> this many terms, long before a digit could reach 2^62.
  integer, parameter :: TERMS_BEFORE_CARRY = 2**28

  !> An exact sum under construction.  `digits` may be summed digit by digit
  !> with another accumulator's (MPI_SUM) once both are normalised.
  type, public :: exact_sum_t
    integer(i8) :: digits(0:EXACT_DIGITS - 1) = 0_i8
    integer :: pending = 0   !< terms since the last carry propagation
  end type exact_sum_t

  public :: exact_add, exact_merge, exact_normalise, exact_value

contains

  !> total += x, exactly.  Non-finite terms are the caller's to refuse.
  pure subroutine exact_add(total, x)
    type(exact_sum_t), intent(inout) :: total
    real(dp), intent(in) :: x
    integer(i8) :: bits, mantissa, low, high, part, sign_of_x
    integer :: biased, bit, digit, offset
    if (x == 0.0_dp) return
    ! IEEE 754 binary64: x = mantissa 2^(bit - 1074) with bit = biased
    ! exponent - 1 (the implicit leading 1 made explicit), or bit = 0 for a
    ! subnormal, read from the bits without floating-point operations.
    bits = transfer(x, bits)
    biased = int(iand(shifta(bits, 52), int(z'7FF', i8)))
    mantissa = iand(bits, int(z'FFFFFFFFFFFFF', i8))
    if (biased > 0) then
      mantissa = ior(mantissa, shiftl(1_i8, 52))
      bit = biased - 1
    else
      bit = 0
    end if
    sign_of_x = 1_i8
    if (bits < 0_i8) sign_of_x = -1_i8
    digit = bit/32
    offset = mod(bit, 32)
    low = iand(mantissa, DIGIT_MASK)
    high = shifta(mantissa, 32)
    ! low 2^offset and high 2^(32 + offset) over three digits.
    part = shiftl(low, offset)
    total%digits(digit) = total%digits(digit) + sign_of_x*iand(part, DIGIT_MASK)
    total%digits(digit + 1) = total%digits(digit + 1) + sign_of_x*shifta(part, 32)
    part = shiftl(high, offset)
    total%digits(digit + 1) = total%digits(digit + 1) + sign_of_x*iand(part, DIGIT_MASK)
    total%digits(digit + 2) = total%digits(digit + 2) + sign_of_x*shifta(part, 32)
    total%pending = total%pending + 1
    if (total%pending >= TERMS_BEFORE_CARRY) call exact_normalise(total)
  end subroutine exact_add

  !> total += other, exactly.
  pure subroutine exact_merge(total, other)
    type(exact_sum_t), intent(inout) :: total
    type(exact_sum_t), intent(in) :: other
    type(exact_sum_t) :: addend
    addend = other
    call exact_normalise(addend)
    call exact_normalise(total)
    total%digits = total%digits + addend%digits
    call exact_normalise(total)
  end subroutine exact_merge

  !> Carries propagated: every digit but the last in [0, 2^32), the last
  !> signed.  The same sum always gives the same digits.
  pure subroutine exact_normalise(total)
    type(exact_sum_t), intent(inout) :: total
    integer(i8) :: carry
    integer :: k
    do k = 0, EXACT_DIGITS - 2
      carry = shifta(total%digits(k), 32)
      total%digits(k) = total%digits(k) - shiftl(carry, 32)
      total%digits(k + 1) = total%digits(k + 1) + carry
    end do
    total%pending = 0
  end subroutine exact_normalise

  !> The sum as a double: its three leading digits, rounded in a fixed order
  !> (within one unit in the last place of the exact sum; the same digits
  !> give the same bits).
  pure real(dp) function exact_value(total) result(value)
    type(exact_sum_t), intent(in) :: total
    type(exact_sum_t) :: magnitude
    real(dp) :: sign_of_sum
    integer :: top, k
    magnitude = total
    call exact_normalise(magnitude)
    sign_of_sum = 1.0_dp
    if (magnitude%digits(EXACT_DIGITS - 1) < 0) then
      sign_of_sum = -1.0_dp
      magnitude%digits = -magnitude%digits
      call exact_normalise(magnitude)
    end if
    top = -1
    do k = EXACT_DIGITS - 1, 0, -1
      if (magnitude%digits(k) /= 0) then
        top = k
        exit
      end if
    end do
    value = 0.0_dp
    if (top < 0) return
    do k = top, max(top - 2, 0), -1
      value = value + scale(real(magnitude%digits(k), dp), 32*k - 1074)
    end do
    value = sign_of_sum*value
  end function exact_value
end module sph_exact_sum
