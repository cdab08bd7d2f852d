!> Columns of reals between all MPI ranks (sphcore's decomposition and its
!> distributed gravity tree): one MPI_Alltoallv, its time and bytes counted.
module sph_mpi_columns
  use mpi_f08
  use sph_kinds, only: dp, i8
  implicit none
  private

  public :: exchange_columns

contains

  !> send_counts(r) columns of sendbuf (in rank order) to rank r, and
  !> recv_counts(r) columns from it into recvbuf (in rank order); `seconds`
  !> and `bytes` (sent to other ranks) grow by this exchange's.
  subroutine exchange_columns(comm, sendbuf, send_counts, recvbuf, recv_counts, seconds, bytes)
    type(MPI_Comm), intent(in) :: comm
    real(dp), intent(in) :: sendbuf(:, :)
    integer, intent(in) :: send_counts(0:), recv_counts(0:)
    real(dp), intent(inout) :: recvbuf(:, :)
    real(dp), intent(inout) :: seconds
    integer(i8), intent(inout) :: bytes
    integer, allocatable :: scount(:), sdispl(:), rcount(:), rdispl(:)
    integer :: r, width, ranks, rank
    real(dp) :: start
    call MPI_Comm_size(comm, ranks)
    call MPI_Comm_rank(comm, rank)
    width = size(sendbuf, 1)
    allocate (scount(0:ranks - 1), sdispl(0:ranks - 1), rcount(0:ranks - 1), rdispl(0:ranks - 1))
    scount = width*send_counts(0:ranks - 1)
    rcount = width*recv_counts(0:ranks - 1)
    sdispl(0) = 0
    rdispl(0) = 0
    do r = 1, ranks - 1
      sdispl(r) = sdispl(r - 1) + scount(r - 1)
      rdispl(r) = rdispl(r - 1) + rcount(r - 1)
    end do
    start = MPI_Wtime()
    call MPI_Alltoallv(sendbuf, scount, sdispl, MPI_DOUBLE_PRECISION, recvbuf, rcount, rdispl, &
                       MPI_DOUBLE_PRECISION, comm)
    seconds = seconds + (MPI_Wtime() - start)
    bytes = bytes + 8_i8*(sum(int(scount, i8)) - scount(rank))
  end subroutine exchange_columns
end module sph_mpi_columns
