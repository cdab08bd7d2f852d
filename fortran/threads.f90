!> How many OpenMP threads a step is worth.
!>
!> A step has some thirty parallel regions; when the whole step is a few
!> thousand neighbour pairs, each region is too short to share, and a thread
!> that another program holds off its core stalls the others at every
!> barrier (measured: a 720-particle 1D tube stepped 95 times slower on 2
!> threads beside a busy OpenMP program than on 1).  The team of a step is
!> therefore the requested number of threads, but at most one per
!> `pairs_per_thread` of work.  Results do not depend on the team size.
module sph_threads
  use sph_kinds, only: dp
  use sph_config, only: sph_options_t, implied_neighbours
  !$ use omp_lib, only: omp_get_max_threads, omp_set_num_threads
  implicit none
  private

  public :: team_t, team_size, enter_team, leave_team

  !> The thread count to restore when a step ends.
  type :: team_t
    integer :: requested = 1
  end type team_t

contains

  !> Threads for `particles` gas particles: `requested`, but at most one per
  !> `pairs_per_thread` neighbour pairs, and at least one.
  pure integer function team_size(opt, requested, particles)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: requested, particles
    real(dp) :: worth

    team_size = max(1, requested)
    if (opt%pairs_per_thread <= 0.0_dp) return
    worth = real(particles, dp)*implied_neighbours(opt)/opt%pairs_per_thread
    if (worth < real(team_size, dp)) team_size = max(1, int(worth))
  end function team_size

  !> Set the team for a step of `particles` gas particles; `team` keeps the
  !> requested count for `leave_team`.
  subroutine enter_team(opt, particles, team)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: particles
    type(team_t), intent(out) :: team

    team%requested = 1
    !$ team%requested = omp_get_max_threads()
    !$ call omp_set_num_threads(team_size(opt, team%requested, particles))
  end subroutine enter_team

  !> Restore the requested thread count.
  subroutine leave_team(team)
    type(team_t), intent(in) :: team

    !$ call omp_set_num_threads(team%requested)
  end subroutine leave_team

end module sph_threads
