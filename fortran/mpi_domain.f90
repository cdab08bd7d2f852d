!> Domain decomposition of sphcore over MPI processes (ranks).
!>
!> Each rank owns the particles of a contiguous range of Morton keys (the
!> space-filling curve of sph_ordering), balanced on the measured cost of the
!> previous steps.  Before each step every rank receives a halo: copies of
!> the particles of other ranks that lie within `reach` of its own particles'
!> bounding box (the minimum image across periodic axes).  The halo drifts
!> with the step exactly as its owners do, and after the density pass the
!> owners' new h, rho, Omega, P, c_s, div v and work fields overwrite the
!> copies (the exchanger hooks of sph_step).  Grids are built in the frame
!> of the whole set (sph_neighbours%grid_frame_t), so every neighbour list,
!> and with it every particle's result, is the same bits as in one process.
!>
!> Only sphcore uses this module; the core's routines see one rank's
!> particles and halo and know nothing of MPI.
module sph_mpi_domain
  use mpi_f08
  use sph_kinds, only: dp, i8
  use sph_errors, only: SPH_OK, SPH_ERR_HALO, SPH_ERR_MEMORY, set_error
  use sph_config, only: sph_options_t, BOUNDARY_PERIODIC, BOUNDARY_MIRROR
  use sph_kernels, only: kernel_support
  use sph_neighbours, only: grid_frame_t
  use sph_step, only: halo_exchanger_t, particle_state_t, step_info_t
  use sph_exact_sum, only: exact_sum_t, exact_normalise, EXACT_DIGITS
  use sph_io_hdf5, only: snapshot_t
  use sph_ordering, only: morton_keys_in, merge_sort
  use sph_gravity_tree, only: gravity_settings_t
  use sph_gravity_mpi, only: distributed_gravity_t, distributed_gravity
  use sph_mpi_columns, only: exchange_rank_columns => exchange_columns
  implicit none
  private

  !> The state of the decomposition of one run (no module variables).
  type, extends(halo_exchanger_t), public :: domain_t
    type(MPI_Comm) :: comm
    integer :: rank = 0
    integer :: ranks = 1
    integer :: ndim = 3
    !> Keys are taken over this box, fixed at the last balancing.
    real(dp) :: key_lower(3) = 0.0_dp, key_extent(3) = 1.0_dp
    !> Rank r owns the keys splitters(r) <= key < splitters(r + 1).
    integer(i8), allocatable :: splitters(:)
    !> Particles owned (the first `owned` of the local arrays) and in the halo.
    integer :: owned = 0
    integer :: halo = 0
    !> The halo of the step: each rank's bounding box and largest h at its
    !> start (boxes(1:3, r) lower corner, (4:6, r) upper, (7, r) h), the
    !> kernel support, the thickening of a redone step, twice the largest drift.
    real(dp), allocatable :: boxes(:, :)
    real(dp) :: support = 2.0_dp, thicken = 1.0_dp, drift_allowance = 0.0_dp
    !> Owned particles sent to rank r as halo: send_index(send_first(r):send_first(r+1)-1).
    integer, allocatable :: send_index(:), send_first(:), send_count(:), recv_count(:)
    !> Positions of all local particles at the start of the step (the drift check).
    real(dp), allocatable :: start_x(:, :)
    !> h of the owned particles at the start of the step (their reach).
    real(dp), allocatable :: start_h(:)
    !> ParticleIDs of the local particles, to name a failing particle as one
    !> process would (by its place in the file, which is its ID there).
    integer(i8), allocatable :: ids(:)
    !> A failure has been agreed on in this step (its message names IDs).
    logical :: failure_agreed = .false.
    ! Totals over the run: halo particles received and bytes sent by this
    ! rank, steps, steps redone for a thin halo, seconds in communication.
    integer(i8) :: halo_received = 0, bytes_sent = 0, steps = 0, redone = 0, balancings = 0
    real(dp) :: comm_seconds = 0.0_dp
    !> The distributed self-gravity tree.
    type(distributed_gravity_t) :: gravity
  contains
    procedure :: frame => domain_frame
    procedure :: exchange_values => domain_exchange_values
    procedure :: agree => domain_agree
    procedure :: any_process => domain_any
    procedure :: self_gravity => domain_self_gravity
    procedure :: sum_over_processes => domain_sum
  end type domain_t

  !> Per-particle fields that travel with a particle: x, v, acc (ndim each)
  !> and these scalars.
  integer, parameter :: SCALARS = 14
  !> Index (after the 3 ndim vector rows) of the ParticleID in a packed column.
  integer, parameter :: ID_FIELD = 11
  !> Fields of a halo update: h, rho, Omega, P, c_s, div v (then the work fields).
  integer, parameter :: UPDATED = 6
  !> The halo holds all particles within this factor of the support of the
  !> largest h (plus the drift); the factor allows h to grow in the step.
  real(dp), parameter, public :: halo_h_factor = 1.25_dp
  !> After the density pass the support of the largest h, times this (an
  !> allowance for h-rho iterates above their root), plus twice the largest
  !> drift must lie within the reach, or the step is redone.
  real(dp), parameter :: iterate_allowance = 1.1_dp

  public :: domain_start, balance, migrate, build_halo, drop_halo, share_to_root, &
            reduce_step_info, global_max, global_min, global_sum, global_sum_int

contains

  !> The ranks of MPI_COMM_WORLD (set ndim before the first balance).
  subroutine domain_start(dom)
    type(domain_t), intent(out) :: dom
    dom%comm = MPI_COMM_WORLD
    call MPI_Comm_rank(dom%comm, dom%rank)
    call MPI_Comm_size(dom%comm, dom%ranks)
    allocate (dom%splitters(0:dom%ranks), dom%send_first(0:dom%ranks), &
              dom%send_count(0:dom%ranks - 1), dom%recv_count(0:dom%ranks - 1))
    dom%splitters = 0_i8
    dom%splitters(dom%ranks) = huge(1_i8)
  end subroutine domain_start

  !> The time-step limits and diagnostics of a step over all ranks (minima
  !> and maxima: exact, so the same as in one process).
  subroutine reduce_step_info(dom, info)
    type(domain_t), intent(in) :: dom
    type(step_info_t), intent(inout) :: info
    real(dp) :: limits(3)
    integer :: iterations(1)
    limits = [info%dt_courant, info%dt_force, info%dt_gravity]
    call MPI_Allreduce(MPI_IN_PLACE, limits, 3, MPI_DOUBLE_PRECISION, MPI_MIN, dom%comm)
    info%dt_courant = limits(1)
    info%dt_force = limits(2)
    info%dt_gravity = limits(3)
    iterations(1) = info%h_iterations
    call MPI_Allreduce(MPI_IN_PLACE, iterations, 1, MPI_INTEGER, MPI_MAX, dom%comm)
    info%h_iterations = iterations(1)
  end subroutine reduce_step_info

  !> New key ranges from the keys of all particles weighted by `cost` (the
  !> measured cost per particle of each rank): rank r gets the keys whose
  !> cumulative cost is about r / ranks of the total, and at least one
  !> particle while there are as many particles as ranks.  No rank holds
  !> more than its own keys: the bounds are found by bisection of the key
  !> range, every rank counting its keys below the trial bounds, and one sum
  !> of those counts over the ranks per bisection step (at most 63 steps for
  !> all bounds at once).  Then the particles move to their owners.  The key
  !> box is the cube on the bounding box of all particles (the box itself on
  !> periodic and walled axes).
  subroutine balance(dom, opt, snap, cost)
    type(domain_t), intent(inout) :: dom
    type(sph_options_t), intent(in) :: opt
    type(snapshot_t), intent(inout) :: snap
    real(dp), intent(in) :: cost
    integer :: axis, n, r, k, ranks
    integer(i8), allocatable :: keys(:), sorted(:), bounds(:)
    integer, allocatable :: order(:)
    real(dp), allocatable :: targets(:), below(:)
    real(dp) :: lower(3), upper(3), totals(2)
    integer(i8) :: total
    integer(i8), allocatable :: first(:)

    n = snap%n
    ranks = dom%ranks
    do axis = 1, 3
      if (axis > dom%ndim) then
        lower(axis) = 0.0_dp
        upper(axis) = 1.0_dp
      else if (opt%boundary(axis) == BOUNDARY_PERIODIC .or. &
               opt%boundary(axis) == BOUNDARY_MIRROR) then
        lower(axis) = opt%lower(axis)
        upper(axis) = opt%upper(axis)
      else
        lower(axis) = global_min(dom, minval(snap%x(axis, 1:n)))
        upper(axis) = global_max(dom, maxval(snap%x(axis, 1:n)))
      end if
    end do
    ! One cube for all axes: the curve then splits space where it is longest
    ! (a tube along x into pieces along x, not into thin slices across it).
    dom%key_lower = lower
    dom%key_extent = max(maxval(upper(1:dom%ndim) - lower(1:dom%ndim)), tiny(1.0_dp))
    allocate (keys(n), sorted(n), order(n), bounds(ranks - 1), targets(ranks - 1), &
              below(ranks - 1), first(0:ranks))
    call morton_keys_in(dom%ndim, n, snap%x, dom%key_lower, dom%key_extent, keys)
    order = [(k, k=1, n)]
    call merge_sort(n, keys, order)
    sorted = keys(order)
    totals = [cost*real(n, dp), real(n, dp)]
    call same_sums(totals)
    total = nint(totals(2), i8)

    ! The cost bounds: the least key with r / ranks of the cost below it.
    targets = [(totals(1)*real(r, dp)/real(ranks, dp), r=1, ranks - 1)]
    call least_keys_above(cost, targets, bounds)
    ! first(r): the place in key order of rank r's first particle; then at
    ! least one particle per rank (the first `total` ranks if fewer).
    do r = 1, ranks - 1
      below(r) = real(count_below(bounds(r)), dp)
    end do
    call same_sums(below)
    first(0) = 1
    first(ranks) = total + 1
    do r = 1, ranks - 1
      if (total >= ranks) then
        first(r) = min(max(nint(below(r), i8) + 1, first(r - 1) + 1), total + 1 - (ranks - r))
      else
        first(r) = min(int(r, i8) + 1, total + 1)
      end if
    end do
    ! Where that moved a bound, the least key with first(r) - 1 particles below.
    if (any([(first(r) /= nint(below(r), i8) + 1, r=1, ranks - 1)])) then
      targets = [(real(first(r) - 1, dp), r=1, ranks - 1)]
      call least_keys_above(1.0_dp, targets, bounds)
    end if
    dom%splitters(0) = 0_i8
    dom%splitters(ranks) = huge(1_i8)
    do r = 1, ranks - 1
      dom%splitters(r) = merge(bounds(r), huge(1_i8), first(r) <= total)
    end do
    call migrate(dom, snap)

  contains

    !> Local keys below `key` (binary search of `sorted`).
    integer function count_below(key) result(m)
      integer(i8), intent(in) :: key
      integer :: low, high, middle
      low = 0
      high = n
      do while (low < high)
        middle = (low + high + 1)/2
        if (sorted(middle) < key) then
          low = middle
        else
          high = middle - 1
        end if
      end do
      m = low
    end function count_below

    !> For each target t, the least key K with sum over ranks of weight x
    !> (keys < K) >= t (huge(1_i8) if none): bisection, one sum over the
    !> ranks a step.
    subroutine least_keys_above(weight, wanted, found)
      real(dp), intent(in) :: weight, wanted(:)
      integer(i8), intent(out) :: found(:)
      integer(i8) :: low(size(wanted)), high(size(wanted)), middle(size(wanted))
      real(dp) :: sums(size(wanted))
      integer :: j
      ! Invariant: the sum below low(j) is under the target, below high(j) it
      ! is not (or high(j) = huge); no key is below 0, so a target of zero or
      ! less is met there.
      low = 0_i8
      high = merge(0_i8, huge(1_i8), wanted <= 0.0_dp)
      do while (any(high - low > 1_i8))
        do j = 1, size(wanted)
          middle(j) = low(j) + (high(j) - low(j))/2_i8
          sums(j) = weight*real(count_below(middle(j)), dp)
        end do
        call same_sums(sums)
        do j = 1, size(wanted)
          if (high(j) - low(j) <= 1_i8) cycle
          if (sums(j) >= wanted(j)) then
            high(j) = middle(j)
          else
            low(j) = middle(j)
          end if
        end do
      end do
      found = high
    end subroutine least_keys_above

    !> Sums over the ranks that are the same bits on every rank (summed on
    !> rank 0 and sent to all; an allreduce need not promise that), so that
    !> every rank takes the same bisection steps.
    subroutine same_sums(values)
      real(dp), intent(inout) :: values(:)
      real(dp) :: summed(size(values))
      call MPI_Reduce(values, summed, size(values), MPI_DOUBLE_PRECISION, MPI_SUM, 0, dom%comm)
      if (dom%rank == 0) values = summed
      call MPI_Bcast(values, size(values), MPI_DOUBLE_PRECISION, 0, dom%comm)
    end subroutine same_sums
  end subroutine balance

  !> Every particle goes to the rank that owns its key.
  subroutine migrate(dom, snap)
    type(domain_t), intent(inout) :: dom
    type(snapshot_t), intent(inout) :: snap
    integer(i8), allocatable :: keys(:)
    integer, allocatable :: destination(:)
    integer :: a, n

    n = snap%n
    allocate (keys(n), destination(n))
    call morton_keys_in(dom%ndim, n, snap%x, dom%key_lower, dom%key_extent, keys)
    do a = 1, n
      destination(a) = owner(keys(a))
    end do
    call redistribute(dom, snap, destination)
    dom%owned = snap%n
    dom%halo = 0
  contains
    !> The rank r with splitters(r) <= key < splitters(r + 1) (bisection).
    pure integer function owner(key)
      integer(i8), intent(in) :: key
      integer :: low, high, middle
      low = 0
      high = dom%ranks - 1
      do while (low < high)
        middle = (low + high + 1)/2
        if (dom%splitters(middle) <= key) then
          low = middle
        else
          high = middle - 1
        end if
      end do
      owner = low
    end function owner
  end subroutine migrate

  !> Send particle a to rank destination(a).  The particles that stay keep
  !> their order at the front of the arrays; those received follow, in the
  !> order of the sending ranks.
  subroutine redistribute(dom, snap, destination)
    type(domain_t), intent(inout) :: dom
    type(snapshot_t), intent(inout) :: snap
    integer, intent(in) :: destination(:)
    integer, allocatable :: send_counts(:), recv_counts(:), order(:), first(:)
    real(dp), allocatable :: sendbuf(:, :), recvbuf(:, :)
    integer :: a, r, width, received, kept, leaving

    width = field_count(snap)
    allocate (send_counts(0:dom%ranks - 1), recv_counts(0:dom%ranks - 1), &
              first(0:dom%ranks))
    send_counts = 0
    do a = 1, snap%n
      if (destination(a) /= dom%rank) &
        send_counts(destination(a)) = send_counts(destination(a)) + 1
    end do
    leaving = sum(send_counts)
    first(0) = 1
    do r = 0, dom%ranks - 1
      first(r + 1) = first(r) + send_counts(r)
    end do
    ! The leaving particles by destination (stable in the local order).
    allocate (order(leaving))
    do a = 1, snap%n
      r = destination(a)
      if (r == dom%rank) cycle
      order(first(r)) = a
      first(r) = first(r) + 1
    end do
    allocate (sendbuf(width, leaving))
    call pack_particles(snap, order, sendbuf)
    call exchange_counts(dom, send_counts, recv_counts)
    received = sum(recv_counts)
    allocate (recvbuf(width, received))
    call exchange_columns(dom, sendbuf, send_counts, recvbuf, recv_counts)
    ! Close the gaps the leaving particles left (in place: kept <= a).
    kept = 0
    do a = 1, snap%n
      if (destination(a) /= dom%rank) cycle
      kept = kept + 1
      if (kept /= a) call move_particle(snap, a, kept)
    end do
    call resize_particles(snap, kept + received, kept)
    call unpack_particles(recvbuf, snap, kept + 1)
  end subroutine redistribute

  !> Particle `from` to the place of particle `to`.
  subroutine move_particle(snap, from, to)
    type(snapshot_t), intent(inout) :: snap
    integer, intent(in) :: from, to
    snap%x(:, to) = snap%x(:, from)
    snap%v(:, to) = snap%v(:, from)
    snap%acc(:, to) = snap%acc(:, from)
    snap%mass(to) = snap%mass(from)
    snap%rho(to) = snap%rho(from)
    snap%u(to) = snap%u(from)
    snap%h(to) = snap%h(from)
    snap%pressure(to) = snap%pressure(from)
    snap%alpha(to) = snap%alpha(from)
    snap%dudt(to) = snap%dudt(from)
    snap%divv(to) = snap%divv(from)
    snap%omega(to) = snap%omega(from)
    snap%sound_speed(to) = snap%sound_speed(from)
    snap%ids(to) = snap%ids(from)
    snap%alpha_u(to) = snap%alpha_u(from)
    snap%potential(to) = snap%potential(from)
    snap%frozen(to) = snap%frozen(from)
    if (snap%relativistic) then
      snap%momentum(:, to) = snap%momentum(:, from)
      snap%energy(to) = snap%energy(from)
    end if
  end subroutine move_particle

  !> Append the halo of this rank for a step of length dt: copies of the
  !> particles b of other ranks r' that are near this rank's bounding box,
  !> closer than reach(b) = thicken (halo_h_factor R max(h_b, h_max) + 2 dt
  !> max(|v| + dt |a|)), h_max the largest h on this rank (sph_step's pairs
  !> are those within R max(h_a, h_b)).
  subroutine build_halo(dom, opt, snap, dt, thicken)
    type(domain_t), intent(inout) :: dom
    type(sph_options_t), intent(in) :: opt
    type(snapshot_t), intent(inout) :: snap
    real(dp), intent(in) :: dt, thicken
    real(dp) :: box(7), speed_max, start
    real(dp), allocatable :: sendbuf(:, :), recvbuf(:, :)
    integer, allocatable :: wanted(:)
    integer :: a, r, nd, owned, width, k, axis

    nd = dom%ndim
    owned = snap%n
    dom%owned = owned
    speed_max = 0.0_dp
    do a = 1, owned
      speed_max = max(speed_max, norm2(snap%v(1:nd, a)) + dt*norm2(snap%acc(1:nd, a)))
    end do
    dom%support = kernel_support(opt%kernel)
    dom%thicken = thicken
    dom%drift_allowance = 2.0_dp*dt*global_max(dom, speed_max)

    ! Bounding boxes and largest h of every rank's particles (empty: lower > upper).
    box = 0.0_dp
    do axis = 1, nd
      box(axis) = minval(snap%x(axis, 1:owned))
      box(3 + axis) = maxval(snap%x(axis, 1:owned))
    end do
    box(7) = maxval(snap%h(1:owned))
    if (.not. allocated(dom%boxes)) allocate (dom%boxes(7, 0:dom%ranks - 1))
    start = MPI_Wtime()
    call MPI_Allgather(box, 7, MPI_DOUBLE_PRECISION, dom%boxes, 7, MPI_DOUBLE_PRECISION, dom%comm)
    dom%comm_seconds = dom%comm_seconds + (MPI_Wtime() - start)

    ! Each owned particle goes to every other rank whose box it is near; a
    ! rank whose box is beyond the reach of this rank's whole box is skipped,
    ! so the cost is O(N_r) times the number of neighbouring ranks.
    dom%send_count = 0
    allocate (wanted(owned*max(dom%ranks - 1, 1)))
    k = 0
    do r = 0, dom%ranks - 1
      ! (A rank without particles, this one or r, has an empty box.)
      if (owned == 0) exit
      if (r == dom%rank .or. dom%boxes(1, r) > dom%boxes(4, r)) cycle
      if (box_gap(opt, nd, dom%boxes(:, dom%rank), dom%boxes(:, r)) >= dom%thicken* &
          (halo_h_factor*dom%support*max(dom%boxes(7, dom%rank), dom%boxes(7, r)) &
           + dom%drift_allowance)) cycle
      do a = 1, owned
        if (box_distance(opt, nd, snap%x(1:nd, a), dom%boxes(:, r)) &
            < dom%thicken*(halo_h_factor*dom%support*max(snap%h(a), dom%boxes(7, r)) &
                           + dom%drift_allowance)) then
          k = k + 1
          wanted(k) = a
          dom%send_count(r) = dom%send_count(r) + 1
        end if
      end do
    end do
    if (allocated(dom%send_index)) deallocate (dom%send_index)
    allocate (dom%send_index(k))
    dom%send_index(1:k) = wanted(1:k)
    dom%send_first(0) = 1
    do r = 0, dom%ranks - 1
      dom%send_first(r + 1) = dom%send_first(r) + dom%send_count(r)
    end do

    width = field_count(snap)
    allocate (sendbuf(width, k))
    call pack_particles(snap, dom%send_index, sendbuf)
    call exchange_counts(dom, dom%send_count, dom%recv_count)
    dom%halo = sum(dom%recv_count)
    allocate (recvbuf(width, dom%halo))
    call exchange_columns(dom, sendbuf, dom%send_count, recvbuf, dom%recv_count)
    call resize_particles(snap, owned + dom%halo, owned)
    call unpack_particles(recvbuf, snap, owned + 1)
    dom%halo_received = dom%halo_received + dom%halo
    if (allocated(dom%start_x)) deallocate (dom%start_x)
    allocate (dom%start_x(nd, snap%n))
    dom%start_x = snap%x(1:nd, 1:snap%n)
    dom%start_h = snap%h(1:owned)
    dom%ids = snap%ids(1:snap%n)
    dom%failure_agreed = .false.
  end subroutine build_halo

  !> Distance between two boxes (lower corners b(1:3), upper b(4:6); 0 when
  !> they overlap), by the minimum image on periodic axes: no point of one
  !> is nearer to the other.
  pure real(dp) function box_gap(opt, nd, b, c) result(d)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: nd
    real(dp), intent(in) :: b(:), c(:)
    real(dp) :: gap, length
    integer :: ax
    d = 0.0_dp
    do ax = 1, nd
      gap = max(0.0_dp, c(ax) - b(3 + ax), b(ax) - c(3 + ax))
      if (opt%boundary(ax) == BOUNDARY_PERIODIC) then
        length = opt%upper(ax) - opt%lower(ax)
        gap = min(gap, max(0.0_dp, c(ax) - (b(3 + ax) + length), (b(ax) + length) - c(3 + ax)), &
                  max(0.0_dp, c(ax) - (b(3 + ax) - length), (b(ax) - length) - c(3 + ax)))
      end if
      d = d + gap*gap
    end do
    d = sqrt(d)
  end function box_gap

  !> Distance from p to a box (lower corner b(1:3), upper b(4:6)), by the
  !> minimum image on periodic axes: the gap to the box of the point alone.
  pure real(dp) function box_distance(opt, nd, p, b) result(d)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: nd
    real(dp), intent(in) :: p(:), b(:)
    real(dp) :: point(6)
    point = 0.0_dp
    point(1:nd) = p(1:nd)
    point(4:3 + nd) = p(1:nd)
    d = box_gap(opt, nd, point, b)
  end function box_distance

  !> Back to the owned particles only.
  subroutine drop_halo(dom, snap)
    type(domain_t), intent(inout) :: dom
    type(snapshot_t), intent(inout) :: snap
    call resize_particles(snap, dom%owned, dom%owned)
    dom%halo = 0
  end subroutine drop_halo

  !> The frame of the whole set: bounds of the open axes, total count,
  !> smallest and largest h, over the owned particles of all ranks.
  subroutine domain_frame(self, opt, s, frame, status, message)
    class(domain_t), intent(inout) :: self
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    type(grid_frame_t), intent(out) :: frame
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    ! Minima of x, minima of -x (the maxima), smallest h, -(largest h):
    ! one reduction for all.
    real(dp) :: extremes(8), start
    integer :: owned, axis

    status = SPH_OK
    message = ''
    owned = s%n - s%halo
    extremes = huge(1.0_dp)
    do axis = 1, opt%ndim
      extremes(axis) = minval(s%x(axis, 1:owned))
      extremes(3 + axis) = minval(-s%x(axis, 1:owned))
    end do
    extremes(7) = minval(s%h(1:owned))
    extremes(8) = minval(-s%h(1:owned))
    start = MPI_Wtime()
    call MPI_Allreduce(MPI_IN_PLACE, extremes, 8, MPI_DOUBLE_PRECISION, MPI_MIN, self%comm)
    frame%count = global_sum_int(self, owned)
    self%comm_seconds = self%comm_seconds + (MPI_Wtime() - start)
    frame%given = .true.
    frame%lower = 0.0_dp
    frame%upper = 0.0_dp
    do axis = 1, opt%ndim
      frame%lower(axis) = extremes(axis)
      frame%upper(axis) = -extremes(3 + axis)
    end do
    frame%h_min = extremes(7)
    frame%h_max = -extremes(8)
  end subroutine domain_frame

  !> The owners' values of the density pass to their halo copies, after a
  !> check that the halo was thick enough for this step.
  subroutine domain_exchange_values(self, opt, s, fields, status, message)
    class(domain_t), intent(inout) :: self
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(inout) :: s
    real(dp), intent(inout) :: fields(:, :)
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    real(dp), allocatable :: sendbuf(:, :), recvbuf(:, :)
    real(dp) :: drift, d(3), length
    integer :: width, k, a, axis, nd

    status = SPH_OK
    message = ''
    nd = opt%ndim
    drift = 0.0_dp
    do a = 1, s%n
      d = 0.0_dp
      d(1:nd) = s%x(1:nd, a) - self%start_x(1:nd, a)
      do axis = 1, nd
        if (opt%boundary(axis) == BOUNDARY_PERIODIC) then
          length = opt%upper(axis) - opt%lower(axis)
          d(axis) = d(axis) - length*anint(d(axis)/length)
        end if
      end do
      drift = max(drift, norm2(d))
    end do
    drift = global_max(self, drift)
    call check_reach(self, opt, s, drift, status, message)
    if (status /= SPH_OK) return

    width = UPDATED + size(fields, 1)
    allocate (sendbuf(width, size(self%send_index)), recvbuf(width, s%halo))
    do k = 1, size(self%send_index)
      a = self%send_index(k)
      sendbuf(1:UPDATED, k) = [s%h(a), s%rho(a), s%omega(a), s%pressure(a), s%sound_speed(a), &
                               s%divv(a)]
      sendbuf(UPDATED + 1:, k) = fields(:, a)
    end do
    call exchange_columns(self, sendbuf, self%send_count, recvbuf, self%recv_count)
    do k = 1, s%halo
      a = s%n - s%halo + k
      s%h(a) = recvbuf(1, k)
      s%rho(a) = recvbuf(2, k)
      s%omega(a) = recvbuf(3, k)
      s%pressure(a) = recvbuf(4, k)
      s%sound_speed(a) = recvbuf(5, k)
      s%divv(a) = recvbuf(6, k)
      fields(:, a) = recvbuf(UPDATED + 1:, k)
    end do
  end subroutine domain_exchange_values

  !> Whether the halo held every pair of the step: a particle b of this rank
  !> not sent to rank r (at the start farther from r's box than its reach)
  !> must now be at least R max(h_b, h_max of r) away from r's particles,
  !> with iterate_allowance on h and twice the largest drift.  Any rank
  !> finding a missed pair makes every rank redo the step (SPH_ERR_HALO).
  subroutine check_reach(dom, opt, s, drift, status, message)
    type(domain_t), intent(inout) :: dom
    type(sph_options_t), intent(in) :: opt
    type(particle_state_t), intent(in) :: s
    real(dp), intent(in) :: drift
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    real(dp), allocatable :: h_max(:)
    real(dp) :: distance, needed, reach, worst(1)
    integer :: a, r, nd

    status = SPH_OK
    message = ''
    nd = opt%ndim
    allocate (h_max(0:dom%ranks - 1))
    call MPI_Allgather(maxval(s%h(1:s%n - s%halo)), 1, MPI_DOUBLE_PRECISION, h_max, 1, &
                       MPI_DOUBLE_PRECISION, dom%comm)
    ! The largest shortfall (needed - distance) of a pair the halo missed.
    worst = -huge(1.0_dp)
    do r = 0, dom%ranks - 1
      if (s%n - s%halo == 0) exit
      if (r == dom%rank .or. dom%boxes(1, r) > dom%boxes(4, r)) cycle
      ! No particle of this rank can be short of a rank whose box is farther
      ! than the largest need.
      if (box_gap(opt, nd, dom%boxes(:, dom%rank), dom%boxes(:, r)) >= iterate_allowance* &
          dom%support*max(maxval(s%h(1:s%n - s%halo)), h_max(r)) + 2.0_dp*drift) cycle
      do a = 1, s%n - s%halo
        distance = box_distance(opt, nd, dom%start_x(1:nd, a), dom%boxes(:, r))
        reach = dom%thicken*(halo_h_factor*dom%support*max(dom%start_h(a), dom%boxes(7, r)) &
                             + dom%drift_allowance)
        if (distance < reach) cycle
        needed = iterate_allowance*dom%support*max(s%h(a), h_max(r)) + 2.0_dp*drift
        worst(1) = max(worst(1), needed - distance)
      end do
    end do
    call MPI_Allreduce(MPI_IN_PLACE, worst, 1, MPI_DOUBLE_PRECISION, MPI_MAX, dom%comm)
    if (worst(1) > 0.0_dp) then
      write (message, '(a,es10.3)') 'the halo missed pairs by up to ', worst(1)
      status = SPH_ERR_HALO
    end if
  end subroutine check_reach

  !> Whether `flag` holds on any rank.
  logical function domain_any(self, flag)
    class(domain_t), intent(inout) :: self
    logical, intent(in) :: flag
    call MPI_Allreduce(flag, domain_any, 1, MPI_LOGICAL, MPI_LOR, self%comm)
  end function domain_any

  !> The failure of the lowest failing rank, on every rank.
  subroutine domain_agree(self, status, message)
    class(domain_t), intent(inout) :: self
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer :: first_failing, codes(1)
    character(len=len(message)) :: text

    first_failing = self%ranks
    if (status /= SPH_OK) first_failing = self%rank
    call MPI_Allreduce(MPI_IN_PLACE, first_failing, 1, MPI_INTEGER, MPI_MIN, self%comm)
    if (first_failing == self%ranks) return
    codes(1) = status
    text = message
    if (self%rank == first_failing .and. .not. self%failure_agreed) call name_by_id(text)
    self%failure_agreed = .true.
    call MPI_Bcast(codes, 1, MPI_INTEGER, first_failing, self%comm)
    call MPI_Bcast(text, len(text), MPI_CHARACTER, first_failing, self%comm)
    status = codes(1)
    message = text
  contains
    !> 'particle K' (K a local index) becomes 'particle ID'.
    subroutine name_by_id(words)
      character(len=*), intent(inout) :: words
      integer :: at, last, local, ios
      character(len=24) :: number
      at = index(words, 'particle ')
      if (at == 0 .or. .not. allocated(self%ids)) return
      at = at + len('particle ')
      last = at - 1
      do while (last < len_trim(words))
        if (verify(words(last + 1:last + 1), '0123456789') /= 0) exit
        last = last + 1
      end do
      if (last < at) return
      read (words(at:last), *, iostat=ios) local
      if (ios /= 0 .or. local < 1 .or. local > size(self%ids)) return
      write (number, '(i0)') self%ids(local)
      words = words(1:at - 1)//trim(number)//words(last + 1:)
    end subroutine name_by_id
  end subroutine domain_agree

  !> Self-gravity of every rank's first `count` (owned) particles from the
  !> distributed tree of the whole set (sph_gravity_mpi): the same bits as
  !> one process.  Its communication counts with the domain's.
  subroutine domain_self_gravity(self, settings, count, x, mass, softening, zeta, acc, &
                                 potential, status, message)
    class(domain_t), intent(inout) :: self
    type(gravity_settings_t), intent(in) :: settings
    integer, intent(in) :: count
    real(dp), intent(in) :: x(:, :), mass(:), softening(:), zeta(:)
    real(dp), intent(inout) :: acc(:, :), potential(:)
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    real(dp) :: seconds
    integer(i8) :: bytes
    seconds = self%gravity%comm_seconds
    bytes = self%gravity%bytes_sent
    call distributed_gravity(self%gravity, self, self%comm, settings, count, x, mass, softening, &
                             zeta, self%ids, acc, potential, status, message)
    self%comm_seconds = self%comm_seconds + (self%gravity%comm_seconds - seconds)
    self%bytes_sent = self%bytes_sent + (self%gravity%bytes_sent - bytes)
  end subroutine domain_self_gravity

  !> The digits of exact sums added over all ranks (integer sums: exact, in
  !> any order), so every rank holds the whole sums; one reduction for all.
  subroutine domain_sum(self, totals)
    class(domain_t), intent(inout) :: self
    type(exact_sum_t), intent(inout) :: totals(:)
    integer(i8), allocatable :: digits(:, :)
    real(dp) :: started
    integer :: k
    if (size(totals) == 0) return
    started = MPI_Wtime()
    allocate (digits(EXACT_DIGITS, size(totals)))
    ! Normalised digits are below 2^32: up to 2^31 ranks cannot overflow.
    do k = 1, size(totals)
      call exact_normalise(totals(k))
      digits(:, k) = totals(k)%digits
    end do
    call MPI_Allreduce(MPI_IN_PLACE, digits, size(digits), MPI_INTEGER8, MPI_SUM, self%comm)
    do k = 1, size(totals)
      totals(k)%digits = digits(:, k)
      call exact_normalise(totals(k))
    end do
    self%comm_seconds = self%comm_seconds + (MPI_Wtime() - started)
  end subroutine domain_sum

  !> Rank `source`'s owned particles to rank 0, into `part` there (the
  !> fields of `snap`, arrays of exactly `part%n`; rank 0's own for source
  !> 0): a snapshot is written rank by rank, so that rank 0 holds one other
  !> rank's share at a time.  Called by every rank for each source in turn.
  subroutine share_to_root(dom, snap, source, part)
    type(domain_t), intent(inout) :: dom
    type(snapshot_t), intent(in) :: snap
    integer, intent(in) :: source
    type(snapshot_t), intent(inout) :: part
    real(dp), allocatable :: buffer(:, :)
    integer :: width, count(1), k

    ! Outside the per-step communication totals, as the gathers before it.
    if (dom%rank /= source .and. dom%rank /= 0) return
    if (source == 0) then
      part = snap
      call resize_particles(part, dom%owned, dom%owned, exact=.true.)
      return
    end if
    width = field_count(snap)
    if (dom%rank == source) then
      allocate (buffer(width, dom%owned))
      call pack_particles(snap, [(k, k=1, dom%owned)], buffer)
      count(1) = dom%owned
      call MPI_Send(count, 1, MPI_INTEGER, 0, source, dom%comm)
      call MPI_Send(buffer, width*dom%owned, MPI_DOUBLE_PRECISION, 0, source, dom%comm)
    else
      call MPI_Recv(count, 1, MPI_INTEGER, source, source, dom%comm, MPI_STATUS_IGNORE)
      allocate (buffer(width, count(1)))
      call MPI_Recv(buffer, width*count(1), MPI_DOUBLE_PRECISION, source, source, dom%comm, &
                    MPI_STATUS_IGNORE)
      call resize_particles(part, count(1), 0, exact=.true.)
      call unpack_particles(buffer, part, 1)
    end if
  end subroutine share_to_root

  ! ------------------------------------------------------------------ helpers

  !> Rows of a packed particle: x, v, acc, the scalars, and in a
  !> relativistic run S and epsilon (what its step evolves).
  pure integer function field_count(snap)
    type(snapshot_t), intent(in) :: snap
    field_count = 3*snap%ndim + SCALARS
    if (snap%relativistic) field_count = field_count + snap%ndim + 1
  end function field_count

  !> Columns of all fields of the particles order(:).
  subroutine pack_particles(snap, order, buffer)
    type(snapshot_t), intent(in) :: snap
    integer, intent(in) :: order(:)
    real(dp), intent(out) :: buffer(:, :)
    integer :: k, a, nd
    nd = snap%ndim
    do k = 1, size(order)
      a = order(k)
      buffer(1:nd, k) = snap%x(1:nd, a)
      buffer(nd + 1:2*nd, k) = snap%v(1:nd, a)
      buffer(2*nd + 1:3*nd, k) = snap%acc(1:nd, a)
      ! IDs travel as doubles: exact below 2^53.
      buffer(3*nd + 1:3*nd + SCALARS, k) = [snap%mass(a), snap%rho(a), snap%u(a), snap%h(a), &
                              snap%pressure(a), snap%alpha(a), snap%dudt(a), snap%divv(a), &
                              snap%omega(a), snap%sound_speed(a), real(snap%ids(a), dp), &
                              snap%alpha_u(a), snap%potential(a), real(snap%frozen(a), dp)]
      if (snap%relativistic) buffer(3*nd + SCALARS + 1:, k) = [snap%momentum(1:nd, a), &
                                                                snap%energy(a)]
    end do
  end subroutine pack_particles

  !> The columns of buffer into the particles first, first + 1, ...
  subroutine unpack_particles(buffer, snap, first)
    real(dp), intent(in) :: buffer(:, :)
    type(snapshot_t), intent(inout) :: snap
    integer, intent(in) :: first
    integer :: k, a, nd, o
    nd = snap%ndim
    o = 3*nd
    do k = 1, size(buffer, 2)
      a = first + k - 1
      if (a > snap%n) exit
      snap%x(1:nd, a) = buffer(1:nd, k)
      snap%v(1:nd, a) = buffer(nd + 1:2*nd, k)
      snap%acc(1:nd, a) = buffer(2*nd + 1:3*nd, k)
      snap%mass(a) = buffer(o + 1, k)
      snap%rho(a) = buffer(o + 2, k)
      snap%u(a) = buffer(o + 3, k)
      snap%h(a) = buffer(o + 4, k)
      snap%pressure(a) = buffer(o + 5, k)
      snap%alpha(a) = buffer(o + 6, k)
      snap%dudt(a) = buffer(o + 7, k)
      snap%divv(a) = buffer(o + 8, k)
      snap%omega(a) = buffer(o + 9, k)
      snap%sound_speed(a) = buffer(o + 10, k)
      snap%ids(a) = nint(buffer(o + ID_FIELD, k), i8)
      snap%alpha_u(a) = buffer(o + 12, k)
      snap%potential(a) = buffer(o + 13, k)
      snap%frozen(a) = nint(buffer(o + 14, k))
      if (snap%relativistic) then
        snap%momentum(1:nd, a) = buffer(o + SCALARS + 1:o + SCALARS + nd, k)
        snap%energy(a) = buffer(o + SCALARS + nd + 1, k)
      end if
    end do
  end subroutine unpack_particles

  !> Room for n particles, the first `keep` kept.  The arrays grow by a
  !> quarter beyond what is needed and never shrink, so that the halo of
  !> every step does not reallocate them (the particles are 1..snap%n);
  !> with `exact` they hold exactly n.
  subroutine resize_particles(snap, n, keep, exact)
    type(snapshot_t), intent(inout) :: snap
    integer, intent(in) :: n, keep
    logical, intent(in), optional :: exact
    integer :: nd, capacity
    logical :: exactly
    nd = snap%ndim
    snap%n = n
    exactly = .false.
    if (present(exact)) exactly = exact
    if (exactly) then
      if (n == size(snap%mass)) return
      capacity = n
    else
      if (n <= size(snap%mass)) return
      capacity = max(n, int(1.25_dp*real(n, dp)))
    end if
    call resize_matrix(snap%x)
    call resize_matrix(snap%v)
    call resize_matrix(snap%acc)
    call resize_vector(snap%mass)
    call resize_vector(snap%rho)
    call resize_vector(snap%u)
    call resize_vector(snap%h)
    call resize_vector(snap%pressure)
    call resize_vector(snap%alpha)
    call resize_vector(snap%dudt)
    call resize_vector(snap%divv)
    call resize_vector(snap%omega)
    call resize_vector(snap%sound_speed)
    call resize_vector(snap%alpha_u)
    call resize_vector(snap%potential)
    call resize_integer(snap%frozen)
    call resize_id(snap%ids)
    if (snap%relativistic) then
      call resize_matrix(snap%momentum)
      call resize_vector(snap%energy)
    end if
  contains
    subroutine resize_matrix(a)
      real(dp), allocatable, intent(inout) :: a(:, :)
      real(dp), allocatable :: b(:, :)
      allocate (b(nd, capacity))
      b(:, 1:keep) = a(:, 1:keep)
      call move_alloc(b, a)
    end subroutine resize_matrix
    subroutine resize_vector(a)
      real(dp), allocatable, intent(inout) :: a(:)
      real(dp), allocatable :: b(:)
      allocate (b(capacity))
      b(1:keep) = a(1:keep)
      call move_alloc(b, a)
    end subroutine resize_vector
    subroutine resize_integer(a)
      integer, allocatable, intent(inout) :: a(:)
      integer, allocatable :: b(:)
      allocate (b(capacity))
      b(1:keep) = a(1:keep)
      call move_alloc(b, a)
    end subroutine resize_integer
    subroutine resize_id(a)
      integer(i8), allocatable, intent(inout) :: a(:)
      integer(i8), allocatable :: b(:)
      allocate (b(capacity))
      b(1:keep) = a(1:keep)
      call move_alloc(b, a)
    end subroutine resize_id
  end subroutine resize_particles

  subroutine exchange_counts(dom, send_counts, recv_counts)
    type(domain_t), intent(inout) :: dom
    integer, intent(in) :: send_counts(0:)
    integer, intent(out) :: recv_counts(0:)
    real(dp) :: start
    start = MPI_Wtime()
    call MPI_Alltoall(send_counts, 1, MPI_INTEGER, recv_counts, 1, MPI_INTEGER, dom%comm)
    dom%comm_seconds = dom%comm_seconds + (MPI_Wtime() - start)
  end subroutine exchange_counts

  !> Columns sendbuf(:, ...) in runs of send_counts(r) to each rank r; the
  !> runs from each rank r (recv_counts(r) columns) arrive in rank order.
  subroutine exchange_columns(dom, sendbuf, send_counts, recvbuf, recv_counts)
    type(domain_t), intent(inout) :: dom
    real(dp), intent(in) :: sendbuf(:, :)
    integer, intent(in) :: send_counts(0:), recv_counts(0:)
    real(dp), intent(inout) :: recvbuf(:, :)
    call exchange_rank_columns(dom%comm, sendbuf, send_counts, recvbuf, recv_counts, &
                               dom%comm_seconds, dom%bytes_sent)
  end subroutine exchange_columns

  real(dp) function global_max(dom, value)
    type(domain_t), intent(in) :: dom
    real(dp), intent(in) :: value
    call MPI_Allreduce(value, global_max, 1, MPI_DOUBLE_PRECISION, MPI_MAX, dom%comm)
  end function global_max

  real(dp) function global_min(dom, value)
    type(domain_t), intent(in) :: dom
    real(dp), intent(in) :: value
    call MPI_Allreduce(value, global_min, 1, MPI_DOUBLE_PRECISION, MPI_MIN, dom%comm)
  end function global_min

  real(dp) function global_sum(dom, value)
    type(domain_t), intent(in) :: dom
    real(dp), intent(in) :: value
    call MPI_Allreduce(value, global_sum, 1, MPI_DOUBLE_PRECISION, MPI_SUM, dom%comm)
  end function global_sum

  integer function global_sum_int(dom, value)
    class(domain_t), intent(in) :: dom
    integer, intent(in) :: value
    call MPI_Allreduce(value, global_sum_int, 1, MPI_INTEGER, MPI_SUM, dom%comm)
  end function global_sum_int
end module sph_mpi_domain
