!> Error status codes returned by every library routine of the core.
!>
!> No routine of the library stops the process: each returns an integer
!> status (`SPH_OK` on success) and a message naming the problem, which the
!> Python layer turns into an exception (fortran-lang/stdlib style).
module sph_errors
  implicit none
  private

  integer, parameter, public :: SPH_OK = 0
  !> The caller passed an invalid option or malformed data.
  integer, parameter, public :: SPH_ERR_INPUT = 1
  !> The initial or evolved state is unphysical (NaN, rho <= 0, u < 0 ...).
  integer, parameter, public :: SPH_ERR_STATE = 2
  !> An iteration did not converge (h-rho iteration).
  integer, parameter, public :: SPH_ERR_CONVERGENCE = 3
  !> The time step collapsed below the allowed minimum.
  integer, parameter, public :: SPH_ERR_TIMESTEP = 4
  !> Geometry does not fit the kernel (box too small for the support ...).
  integer, parameter, public :: SPH_ERR_GEOMETRY = 5
  !> Memory could not be allocated.
  integer, parameter, public :: SPH_ERR_MEMORY = 6
  !> sphcore with MPI: a process's halo turned out thinner than the step
  !> needed (the step is redone with a thicker one; never an end state).
  integer, parameter, public :: SPH_ERR_HALO = 7

  !> Length of the message buffer shared with the API.
  integer, parameter, public :: MESSAGE_LEN = 256

  public :: set_error

contains

  !> Record an error: set the status and the message (truncated to fit).
  pure subroutine set_error(status, message, code, text)
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer, intent(in) :: code
    character(len=*), intent(in) :: text
    status = code
    message = text
  end subroutine set_error
end module sph_errors
