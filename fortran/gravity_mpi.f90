!> Self-gravity over MPI processes with the forces of the one-process tree,
!> bit for bit (sphcore; the tree is sph_gravity_tree, the pieces
!> sph_gravity_let).  One evaluation:
!>
!> 1. The cube of the keys and the whole set's count, zeta terms and largest
!>    softening reach (reductions: exact).
!> 2. The top nodes, split level by level from the whole set's counts (one
!>    sum of the children's counts per level): every node the walk's first
!>    tasks split (sph_gravity_tree%task_threshold) and, for the balance,
!>    every node of more than 1/(16 P) of the set.  The nodes below them are
!>    the cells, in key order.
!> 3. Each cell owned by the rank that holds most of its particles; each
!>    particle is sent to the owner of its cell (its guest), which builds the
!>    cell's tree whole: the one-process nodes and moments.
!> 4. Each process sends each other one the records of its cells' nodes that
!>    the other's walk may open (sph_gravity_let), given the other's box
!>    and largest leaf.
!> 5. Each process assembles its tree, combines the top nodes' moments,
!>    takes their radii as the largest over all processes, walks and sums
!>    the fields of its guests, and sends them back to their owners.
!> Communication is point to point, except for the per-process boxes and
!> the top nodes' counts and radii: no process holds the whole set.
module sph_gravity_mpi
  use mpi_f08
  use sph_kinds, only: dp, i8
  use sph_errors, only: SPH_OK, SPH_ERR_MEMORY, SPH_ERR_STATE, set_error
  use sph_kernels, only: kernel_support
  use sph_ordering, only: merge_sort
  use sph_step, only: halo_exchanger_t
  use sph_gravity_tree, only: gravity_tree_t, gravity_settings_t, build_forest, gravity_keys, &
                              mark_relevant, evaluate_tree, task_threshold, leaf_size, key_bits
  use sph_mpi_columns, only: exchange_columns
  use sph_gravity_let, only: top_tree_t, record_buffer_t, select_records, assemble_tree, &
                             top_radius_parts, set_top_radius, clear_records, NODE_RECORD, &
                             PARTICLE_RECORD, received_particles_used, prefix_range
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  implicit none
  private

  !> Reals per particle sent to its cell's owner: x, mass, h, zeta / Omega, ID.
  integer, parameter :: GUEST_RECORD = 7
  !> Reals per field sent back: acceleration and potential.
  integer, parameter :: FIELD_RECORD = 4
  !> The cells are at most 1/(cells_per_process P) of the set, for the balance.
  integer, parameter :: cells_per_process = 16

  !> The state of the distributed tree of one run (no module variables).
  type, public :: distributed_gravity_t
    !> This process's cells, and its assembled tree.
    type(gravity_tree_t) :: forest, tree
    type(top_tree_t) :: top
    !> The cells in key order: level, prefix, first key, particles, owner.
    integer :: cells = 0
    integer, allocatable :: cell_level(:), cell_count(:), cell_owner(:)
    integer(i8), allocatable :: cell_prefix(:), cell_key(:)
    !> Records for each other process, and those received.
    type(record_buffer_t), allocatable :: outgoing(:)
    type(record_buffer_t) :: received
    ! Totals over the run: evaluations, particles sent to another process's
    ! cell, node and particle records received, received particles the walk
    ! summed directly, bytes sent, seconds in communication.
    integer(i8) :: evaluations = 0, guests_sent = 0, nodes_received = 0, &
                   particles_received = 0, particles_used = 0, bytes_sent = 0
    real(dp) :: comm_seconds = 0.0_dp
  end type distributed_gravity_t

  public :: distributed_gravity

contains

  !> Acceleration and potential per unit mass (acc, potential) of this
  !> process's `n_local` particles (x, mass, softening, zeta_over_omega, ids)
  !> from the tree of every process's particles: the same bits as
  !> sph_gravity_tree%compute_gravity of the whole set in ID order.  Every
  !> process returns the status they agree on (exchanger%agree).
  subroutine distributed_gravity(dg, exchanger, comm, settings, n_local, x, mass, softening, &
                                 zeta_over_omega, ids, acc, potential, status, message)
    type(distributed_gravity_t), intent(inout) :: dg
    class(halo_exchanger_t), intent(inout) :: exchanger
    type(MPI_Comm), intent(in) :: comm
    type(gravity_settings_t), intent(in) :: settings
    integer, intent(in) :: n_local
    real(dp), intent(in) :: x(:, :), mass(:), softening(:), zeta_over_omega(:)
    integer(i8), intent(in) :: ids(:)
    real(dp), intent(inout) :: acc(:, :), potential(:)
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: rank, ranks, total, zeta_count, guests, stat, k
    real(dp) :: lower(3), side, reach_max, support
    integer(i8), allocatable :: keys(:), sorted(:)
    integer, allocatable :: key_order(:), send_counts(:), recv_counts(:), sent_slot(:)
    real(dp), allocatable :: guest(:, :), field(:, :)

    status = SPH_OK
    message = ''
    call MPI_Comm_rank(comm, rank)
    call MPI_Comm_size(comm, ranks)
    support = kernel_support(settings%kernel)
    dg%evaluations = dg%evaluations + 1
    allocate (keys(max(n_local, 1)), sorted(max(n_local, 1)), key_order(max(n_local, 1)), &
              send_counts(0:ranks - 1), recv_counts(0:ranks - 1), sent_slot(max(n_local, 1)), &
              stat=stat)
    if (stat /= 0) call set_error(status, message, SPH_ERR_MEMORY, &
                                  'gravity: cannot allocate the distributed tree')
    if (status == SPH_OK .and. n_local > 0) then
      if (.not. all(ieee_is_finite(x(1:3, 1:n_local)))) &
        call set_error(status, message, SPH_ERR_STATE, 'gravity: a position is not finite')
    end if
    call exchanger%agree(status, message)
    if (status /= SPH_OK) return

    call whole_set(lower, side, total, zeta_count, reach_max)
    if (total == 0) return
    call gravity_keys(n_local, x, lower, side, keys)
    do k = 1, n_local
      key_order(k) = k
    end do
    call merge_sort(n_local, keys, key_order)
    sorted(1:n_local) = keys(key_order(1:n_local))
    call split_top(dg, comm, ranks, total, n_local, sorted)
    call send_guests(guests)
    call build_forest(dg%forest, settings, guests, guest(1:3, :), guest(4, :), guest(5, :), &
                      guest(6, :), lower, side, dg%cell_level(owned_cells()), &
                      dg%cell_prefix(owned_cells()), status, message, &
                      ids=nint(guest(7, 1:guests), i8))
    call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    call exchange_records()
    call assemble_tree(dg%tree, dg%forest, dg%top, dg%received, support, status, message)
    call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    call top_radii()
    dg%tree%total = total
    dg%tree%zeta_terms = zeta_count > 0
    call mark_relevant(dg%tree)
    allocate (field(FIELD_RECORD, max(dg%tree%n, 1)))
    call evaluate_tree(dg%tree, settings, field(1:3, :), field(4, :), status, message)
    call exchanger%agree(status, message)
    if (status /= SPH_OK) return
    dg%particles_used = dg%particles_used + received_particles_used(dg%tree, dg%forest%n)
    call return_fields()

  contains

    !> The cube of the keys, the whole set's count and zeta terms, and the
    !> largest softening reach.
    subroutine whole_set(lower, side, total, zeta_count, reach_max)
      real(dp), intent(out) :: lower(3), side, reach_max
      integer, intent(out) :: total, zeta_count
      real(dp) :: extremes(7)
      integer :: counts(2), axis
      real(dp) :: started
      started = MPI_Wtime()
      extremes = huge(1.0_dp)
      do axis = 1, 3
        if (n_local > 0) extremes(axis) = minval(x(axis, 1:n_local))
        if (n_local > 0) extremes(3 + axis) = -maxval(x(axis, 1:n_local))
      end do
      if (n_local > 0) extremes(7) = -maxval(support*softening(1:n_local))
      counts = [n_local, count(zeta_over_omega(1:n_local) /= 0.0_dp)]
      call MPI_Allreduce(MPI_IN_PLACE, extremes, 7, MPI_DOUBLE_PRECISION, MPI_MIN, comm)
      call MPI_Allreduce(MPI_IN_PLACE, counts, 2, MPI_INTEGER, MPI_SUM, comm)
      dg%comm_seconds = dg%comm_seconds + (MPI_Wtime() - started)
      lower = extremes(1:3)
      side = 0.0_dp
      do axis = 1, 3
        side = max(side, -extremes(3 + axis) - lower(axis))
      end do
      reach_max = -extremes(7)
      total = counts(1)
      zeta_count = counts(2)
    end subroutine whole_set

    !> Indices (in key order) of the cells this process owns.
    function owned_cells() result(cells)
      integer, allocatable :: cells(:)
      integer :: c
      cells = pack([(c, c=1, dg%cells)], dg%cell_owner(1:dg%cells) == rank)
    end function owned_cells

    !> Each particle to the owner of its cell: `guests` particles arrive
    !> (in the order of their senders' ranks), sent_slot remembers where
    !> this process's went.
    subroutine send_guests(guests)
      integer, intent(out) :: guests
      integer, allocatable :: dest(:), fill(:)
      real(dp), allocatable :: outbound(:, :)
      integer :: a, r
      real(dp) :: started
      allocate (dest(max(n_local, 1)), fill(0:ranks - 1), outbound(GUEST_RECORD, max(n_local, 1)))
      send_counts = 0
      do a = 1, n_local
        dest(a) = dg%cell_owner(cell_of(keys(a)))
        send_counts(dest(a)) = send_counts(dest(a)) + 1
      end do
      fill(0) = 1
      do r = 1, ranks - 1
        fill(r) = fill(r - 1) + send_counts(r - 1)
      end do
      do a = 1, n_local
        outbound(:, fill(dest(a))) = [x(1:3, a), mass(a), softening(a), zeta_over_omega(a), &
                                      real(ids(a), dp)]
        sent_slot(fill(dest(a))) = a
        fill(dest(a)) = fill(dest(a)) + 1
      end do
      dg%guests_sent = dg%guests_sent + (n_local - send_counts(rank))
      started = MPI_Wtime()
      call MPI_Alltoall(send_counts, 1, MPI_INTEGER, recv_counts, 1, MPI_INTEGER, comm)
      dg%comm_seconds = dg%comm_seconds + (MPI_Wtime() - started)
      guests = sum(recv_counts)
      if (allocated(guest)) deallocate (guest)
      allocate (guest(GUEST_RECORD, max(guests, 1)))
      call exchange_columns(comm, outbound, send_counts, guest, recv_counts, dg%comm_seconds, &
                            dg%bytes_sent)
    end subroutine send_guests

    !> The cell holding `key` (the last whose first key is not above it).
    integer function cell_of(key) result(left)
      integer(i8), intent(in) :: key
      integer :: right, middle
      left = 1
      right = dg%cells
      do while (left < right)
        middle = (left + right + 1)/2
        if (dg%cell_key(middle) <= key) then
          left = middle
        else
          right = middle - 1
        end if
      end do
    end function cell_of

    !> Each process's cells (their boxes and largest leaf radii) to all;
    !> then the records each other process needs of this one's cells, and
    !> theirs of this.
    subroutine exchange_records()
      real(dp), allocatable :: boxes(:, :), mine(:, :), outbound(:, :), inbound(:, :)
      integer, allocatable :: roots(:), root_of(:), counts_out(:, :), counts_in(:, :), &
                              rdispls(:), cells_of(:), first_cell(:)
      integer :: r, node, n_out, p_out, n_in, p_in, c, k
      real(dp) :: started
      associate (forest => dg%forest)
        roots = pack([(node, node=1, forest%node_count)], forest%parent(1:forest%node_count) == 0)
        ! Each node's root (parents come before their children).
        allocate (root_of(max(forest%node_count, 1)), mine(7, max(size(roots), 1)))
        do c = 1, size(roots)
          root_of(roots(c)) = c
        end do
        do node = 1, forest%node_count
          if (forest%parent(node) /= 0) root_of(node) = root_of(forest%parent(node))
        end do
        do c = 1, size(roots)
          node = roots(c)
          k = forest%first(node)
          associate (last => forest%first(node) + forest%count(node) - 1)
            mine(1:6, c) = [minval(forest%px(k:last)), minval(forest%py(k:last)), &
                            minval(forest%pz(k:last)), maxval(forest%px(k:last)), &
                            maxval(forest%py(k:last)), maxval(forest%pz(k:last))]
          end associate
          mine(7, c) = 0.0_dp
        end do
        do node = 1, forest%node_count
          if (forest%child_count(node) == 0) &
            mine(7, root_of(node)) = max(mine(7, root_of(node)), forest%radius(node))
        end do
      end associate
      ! Every process's cells, in rank order.
      allocate (cells_of(0:ranks - 1), first_cell(0:ranks), counts_out(2, 0:ranks - 1), &
                counts_in(2, 0:ranks - 1), rdispls(0:ranks - 1))
      cells_of = 0
      do c = 1, dg%cells
        cells_of(dg%cell_owner(c)) = cells_of(dg%cell_owner(c)) + 1
      end do
      first_cell(0) = 1
      do r = 0, ranks - 1
        first_cell(r + 1) = first_cell(r) + cells_of(r)
      end do
      allocate (boxes(7, max(dg%cells, 1)))
      call displacements(7*cells_of, rdispls)
      started = MPI_Wtime()
      call MPI_Allgatherv(mine, 7*size(roots), MPI_DOUBLE_PRECISION, boxes, 7*cells_of, rdispls, &
                          MPI_DOUBLE_PRECISION, comm)
      dg%comm_seconds = dg%comm_seconds + (MPI_Wtime() - started)
      if (.not. allocated(dg%outgoing)) allocate (dg%outgoing(0:ranks - 1))
      counts_out = 0
      do r = 0, ranks - 1
        call clear_records(dg%outgoing(r))
        if (r == rank) cycle
        call select_records(dg%forest, roots, boxes(:, first_cell(r):first_cell(r + 1) - 1), &
                            reach_max, settings%opening_angle, dg%outgoing(r))
        counts_out(:, r) = [dg%outgoing(r)%nodes, dg%outgoing(r)%particles]
      end do
      started = MPI_Wtime()
      call MPI_Alltoall(counts_out, 2, MPI_INTEGER, counts_in, 2, MPI_INTEGER, comm)
      dg%comm_seconds = dg%comm_seconds + (MPI_Wtime() - started)
      ! Nodes, then particles: each packed in rank order.
      n_out = sum(counts_out(1, :))
      p_out = sum(counts_out(2, :))
      n_in = sum(counts_in(1, :))
      p_in = sum(counts_in(2, :))
      allocate (outbound(NODE_RECORD, max(n_out, 1)), inbound(NODE_RECORD, max(n_in, 1)))
      node = 0
      do r = 0, ranks - 1
        outbound(:, node + 1:node + counts_out(1, r)) = dg%outgoing(r)%node(:, 1:counts_out(1, r))
        node = node + counts_out(1, r)
      end do
      call exchange_columns(comm, outbound, counts_out(1, :), inbound, counts_in(1, :), &
                            dg%comm_seconds, dg%bytes_sent)
      call move_alloc(inbound, dg%received%node)
      dg%received%nodes = n_in
      deallocate (outbound)
      allocate (outbound(PARTICLE_RECORD, max(p_out, 1)), inbound(PARTICLE_RECORD, max(p_in, 1)))
      node = 0
      do r = 0, ranks - 1
        outbound(:, node + 1:node + counts_out(2, r)) = &
          dg%outgoing(r)%particle(:, 1:counts_out(2, r))
        node = node + counts_out(2, r)
      end do
      call exchange_columns(comm, outbound, counts_out(2, :), inbound, counts_in(2, :), &
                            dg%comm_seconds, dg%bytes_sent)
      call move_alloc(inbound, dg%received%particle)
      dg%received%particles = p_in
      dg%nodes_received = dg%nodes_received + n_in
      dg%particles_received = dg%particles_received + p_in
    end subroutine exchange_records

    !> The top nodes' radii: the largest distance over every process's particles.
    subroutine top_radii()
      real(dp), allocatable :: r2(:)
      real(dp) :: started
      allocate (r2(max(dg%top%count, 1)))
      call top_radius_parts(dg%tree, dg%forest, dg%top, r2)
      started = MPI_Wtime()
      if (dg%top%count > 0) &
        call MPI_Allreduce(MPI_IN_PLACE, r2, dg%top%count, MPI_DOUBLE_PRECISION, MPI_MAX, comm)
      dg%comm_seconds = dg%comm_seconds + (MPI_Wtime() - started)
      call set_top_radius(dg%tree, dg%top, r2)
    end subroutine top_radii

    !> The guests' fields back to the processes they came from.
    subroutine return_fields()
      real(dp), allocatable :: inbound(:, :)
      integer :: k
      allocate (inbound(FIELD_RECORD, max(n_local, 1)))
      call exchange_columns(comm, field, recv_counts, inbound, send_counts, dg%comm_seconds, &
                            dg%bytes_sent)
      do k = 1, n_local
        acc(1:3, sent_slot(k)) = inbound(1:3, k)
        potential(sent_slot(k)) = inbound(4, k)
      end do
    end subroutine return_fields
  end subroutine distributed_gravity

  !> The top nodes and the cells from the whole set's counts, level by
  !> level; then the cells' owners.
  !> `sorted` holds this process's keys in order.
  subroutine split_top(dg, comm, ranks, total, n_local, sorted)
    type(distributed_gravity_t), intent(inout) :: dg
    type(MPI_Comm), intent(in) :: comm
    integer, intent(in) :: ranks, total, n_local
    integer(i8), intent(in) :: sorted(:)
    integer, allocatable :: level_count(:), next_count(:), children(:), cell_order(:)
    integer(i8), allocatable :: level_prefix(:), next_prefix(:), first_keys(:)
    integer :: level, j, octant, nodes, splits, threshold, balance, c, rank
    integer(i8) :: child
    integer, allocatable :: holders(:, :)
    logical, allocatable :: split(:)

    threshold = task_threshold(total)
    balance = total/(cells_per_process*ranks)
    dg%top%count = 0
    dg%cells = 0
    call reserve_top(16)
    call reserve_cells(64)
    allocate (level_prefix(1), level_count(1))
    level_prefix(1) = 0_i8
    level_count(1) = total
    do level = 0, key_bits
      nodes = size(level_prefix)
      if (nodes == 0) exit
      split = level_count > leaf_size .and. level < key_bits .and. &
              (level_count > threshold .or. level_count > balance)
      splits = count(split)
      ! This process's counts of the split nodes' children, summed over all.
      allocate (children(max(8*splits, 1)))
      j = 0
      do c = 1, nodes
        if (.not. split(c)) cycle
        do octant = 0, 7
          j = j + 1
          child = ior(ishft(level_prefix(c), 3), int(octant, i8))
          children(j) = keys_under(child, level + 1)
        end do
      end do
      if (splits > 0) &
        call MPI_Allreduce(MPI_IN_PLACE, children, 8*splits, MPI_INTEGER, MPI_SUM, comm)
      allocate (next_prefix(8*splits), next_count(8*splits))
      j = 0
      splits = 0
      do c = 1, nodes
        if (.not. split(c)) then
          call add_cell(level, level_prefix(c), level_count(c))
          cycle
        end if
        call add_top(level, level_prefix(c), level_count(c), count(children(8*splits + 1: &
                                                                             8*splits + 8) > 0))
        do octant = 0, 7
          if (children(8*splits + octant + 1) == 0) cycle
          j = j + 1
          next_prefix(j) = ior(ishft(level_prefix(c), 3), int(octant, i8))
          next_count(j) = children(8*splits + octant + 1)
        end do
        splits = splits + 1
      end do
      level_prefix = next_prefix(1:j)
      level_count = next_count(1:j)
      deallocate (children, next_prefix, next_count)
    end do

    ! The cells in key order (their first keys).
    allocate (first_keys(dg%cells), cell_order(dg%cells))
    do c = 1, dg%cells
      first_keys(c) = ishft(dg%cell_prefix(c), 3*(key_bits - dg%cell_level(c)))
      cell_order(c) = c
    end do
    call merge_sort(dg%cells, first_keys, cell_order)
    dg%cell_level(1:dg%cells) = dg%cell_level(cell_order)
    dg%cell_prefix(1:dg%cells) = dg%cell_prefix(cell_order)
    dg%cell_count(1:dg%cells) = dg%cell_count(cell_order)
    dg%cell_key(1:dg%cells) = first_keys(cell_order)
    ! Each cell to the rank that owns most of its particles (the lowest such
    ! rank on a tie): few particles travel, and the gravity work follows the
    ! domains, whose balance weighs each rank's measured step time.
    allocate (holders(2, max(dg%cells, 1)))
    call MPI_Comm_rank(comm, rank)
    do c = 1, dg%cells
      holders(:, c) = [keys_under(dg%cell_prefix(c), dg%cell_level(c)), rank]
    end do
    if (dg%cells > 0) &
      call MPI_Allreduce(MPI_IN_PLACE, holders, dg%cells, MPI_2INTEGER, MPI_MAXLOC, comm)
    dg%cell_owner(1:dg%cells) = holders(2, 1:dg%cells)

  contains

    !> This process's keys under `prefix` at `level` (a range of `sorted`).
    integer function keys_under(prefix, level)
      integer(i8), intent(in) :: prefix
      integer, intent(in) :: level
      integer :: lo, hi
      call prefix_range(sorted(1:n_local), level, prefix, lo, hi)
      keys_under = hi - lo + 1
    end function keys_under

    subroutine add_top(level, prefix, particles, children)
      integer, intent(in) :: level, particles, children
      integer(i8), intent(in) :: prefix
      if (dg%top%count == size(dg%top%level)) call reserve_top(2*dg%top%count)
      dg%top%count = dg%top%count + 1
      dg%top%level(dg%top%count) = level
      dg%top%prefix(dg%top%count) = prefix
      dg%top%particles(dg%top%count) = particles
      dg%top%children(dg%top%count) = children
    end subroutine add_top

    subroutine add_cell(level, prefix, particles)
      integer, intent(in) :: level, particles
      integer(i8), intent(in) :: prefix
      if (dg%cells == size(dg%cell_level)) call reserve_cells(2*dg%cells)
      dg%cells = dg%cells + 1
      dg%cell_level(dg%cells) = level
      dg%cell_prefix(dg%cells) = prefix
      dg%cell_count(dg%cells) = particles
    end subroutine add_cell

    subroutine reserve_top(capacity)
      integer, intent(in) :: capacity
      integer :: keep
      keep = dg%top%count
      call grow_int(dg%top%level, capacity, keep)
      call grow_int(dg%top%particles, capacity, keep)
      call grow_int(dg%top%children, capacity, keep)
      call grow_int(dg%top%node, capacity, keep)
      call grow_int8(dg%top%prefix, capacity, keep)
    end subroutine reserve_top

    subroutine reserve_cells(capacity)
      integer, intent(in) :: capacity
      integer :: keep
      keep = dg%cells
      call grow_int(dg%cell_level, capacity, keep)
      call grow_int(dg%cell_count, capacity, keep)
      call grow_int(dg%cell_owner, capacity, keep)
      call grow_int8(dg%cell_prefix, capacity, keep)
      call grow_int8(dg%cell_key, capacity, keep)
    end subroutine reserve_cells
  end subroutine split_top

  !> Room for `capacity` entries, keeping the first `keep`.
  subroutine grow_int(array, capacity, keep)
    integer, allocatable, intent(inout) :: array(:)
    integer, intent(in) :: capacity, keep
    integer, allocatable :: copy(:)
    if (allocated(array)) then
      if (size(array) >= capacity) return
    end if
    allocate (copy(capacity))
    if (keep > 0) copy(1:keep) = array(1:keep)
    call move_alloc(copy, array)
  end subroutine grow_int

  subroutine grow_int8(array, capacity, keep)
    integer(i8), allocatable, intent(inout) :: array(:)
    integer, intent(in) :: capacity, keep
    integer(i8), allocatable :: copy(:)
    if (allocated(array)) then
      if (size(array) >= capacity) return
    end if
    allocate (copy(capacity))
    if (keep > 0) copy(1:keep) = array(1:keep)
    call move_alloc(copy, array)
  end subroutine grow_int8

  !> Exclusive prefix sums of counts (the displacements of MPI_Allgatherv).
  subroutine displacements(counts, displs)
    integer, intent(in) :: counts(0:)
    integer, intent(out) :: displs(0:)
    integer :: r
    displs(0) = 0
    do r = 1, size(counts) - 1
      displs(r) = displs(r - 1) + counts(r - 1)
    end do
  end subroutine displacements
end module sph_gravity_mpi
