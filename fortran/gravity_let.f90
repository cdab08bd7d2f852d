!> A self-gravity tree spread over processes, without the communication
!> (sph_gravity_mpi moves the records this module writes and reads).
!>
!> The whole set's tree (sph_gravity_tree) is cut into top nodes, split from
!> the whole set's counts and held by every process, and the cells below
!> them, each built whole by the one process its particles are sent to.  A
!> process then receives, from each other one, the records of the nodes its
!> walk may open (its locally essential tree, Salmon & Warren 1994; Dubinski
!> 1996) and assembles a tree with the one-process tree's nodes, moments and
!> order: the walk over it gives every particle of its own the same
!> interaction lists, so the same bits, as one process with the whole set.
!>
!> Which nodes a walk opens.  The walk opens a node B of another process
!> against a node A holding one of this process's particles p when the pair
!> is not accepted and B is the one split.  Then r_A <= a = max(r_B, the
!> largest leaf radius l of this process) (the larger node is split, or a
!> leaf pairs with a node it cannot split), |z_A - p| <= r_A, and the pair
!> fails acceptance (sph_gravity_tree%accept): d <= (r_A + r_B) / theta or
!> d < r_A + r_B + reach_max.  With d >= dist(z_B, box) - a for the box of
!> this process's particles, B is opened (its children, or a leaf's
!> particles, sent) when
!>     dist(z_B, box) - a <= max((a + r_B) / theta, a + r_B + reach_max).
!> A walk that still needs an absent node is an error (never a wrong force).
module sph_gravity_let
  use sph_kinds, only: dp, i8
  use sph_errors, only: SPH_OK, SPH_ERR_STATE, SPH_ERR_MEMORY, set_error
  use sph_ordering, only: merge_sort
  use sph_gravity_tree, only: gravity_tree_t, key_bits, NMOMENTS, ensure_nodes, &
                              allocate_particles, combine_children, distance2
  implicit none
  private

  !> Reals per node record and per particle record.
  integer, parameter, public :: NODE_RECORD = 7 + NMOMENTS, PARTICLE_RECORD = 6
  ! Fields of a node record: level, Morton prefix (its bits), particles,
  ! children, held (1) or not (0), moments, radius, reach.
  integer, parameter :: R_LEVEL = 1, R_PREFIX = 2, R_COUNT = 3, R_CHILDREN = 4, R_HELD = 5, &
                        R_MOMENTS = 6, R_RADIUS = R_MOMENTS + NMOMENTS, R_REACH = R_RADIUS + 1
  !> Relative allowance of the opening test for round-off (sending more
  !> than the walk needs costs bytes only).
  real(dp), parameter :: slack = 1.0e-10_dp

  !> The nodes every process holds: those split from the whole set's counts,
  !> in (level, prefix) order, and their places in the assembled tree.
  type, public :: top_tree_t
    integer :: count = 0
    integer, allocatable :: level(:), children(:), particles(:), node(:)
    integer(i8), allocatable :: prefix(:)
  end type top_tree_t

  !> Node and particle records (one destination's, or all received).
  type, public :: record_buffer_t
    integer :: nodes = 0, particles = 0
    real(dp), allocatable :: node(:, :), particle(:, :)
  end type record_buffer_t

  public :: select_records, assemble_tree, top_radius_parts, set_top_radius, clear_records, &
            received_particles_used, prefix_range

contains

  subroutine clear_records(buffer)
    type(record_buffer_t), intent(inout) :: buffer
    buffer%nodes = 0
    buffer%particles = 0
    if (.not. allocated(buffer%node)) then
      allocate (buffer%node(NODE_RECORD, 256), buffer%particle(PARTICLE_RECORD, 1024))
    end if
  end subroutine clear_records

  !> Append to `buffer` what a process needs of `forest` (this process's
  !> cells, whose roots are root_nodes): a record of every root, and below
  !> an opened node the records of its children, or a leaf's particles.
  !> The other process is described by its cells: boxes(1:6, c) the lower
  !> and upper corners of cell c's particles, boxes(7, c) its largest leaf
  !> radius (a node is opened if it is for any of them; the test of the
  !> module's header holds for each cell, with the cell's box and leaves).
  !> reach_max is the largest softening reach of all particles.
  subroutine select_records(forest, root_nodes, boxes, reach_max, theta, buffer)
    type(gravity_tree_t), intent(in) :: forest
    integer, intent(in) :: root_nodes(:)
    real(dp), intent(in) :: boxes(:, :), reach_max, theta
    type(record_buffer_t), intent(inout) :: buffer
    integer, allocatable :: stack(:)
    integer :: top, node, c, r
    allocate (stack(64))
    do r = 1, size(root_nodes)
      top = 1
      stack(1) = root_nodes(r)
      do while (top > 0)
        node = stack(top)
        top = top - 1
        if (.not. opened(node)) then
          call add_node(node, .false.)
          cycle
        end if
        call add_node(node, .true.)
        if (forest%child_count(node) == 0) then
          call add_particles(node)
          cycle
        end if
        ! Children pushed last first, so they are written in child order.
        do c = forest%child_first(node) + forest%child_count(node) - 1, forest%child_first(node), -1
          if (top == size(stack)) call grow_stack()
          top = top + 1
          stack(top) = c
        end do
      end do
    end do

  contains

    logical function opened(node)
      integer, intent(in) :: node
      real(dp) :: gap(3), distance, a, bound
      integer :: cell
      opened = size(boxes, 2) > 0 .and. theta <= 0.0_dp
      if (opened .or. theta <= 0.0_dp) return
      do cell = 1, size(boxes, 2)
        gap = max(boxes(1:3, cell) - forest%moments(2:4, node), 0.0_dp, &
                  forest%moments(2:4, node) - boxes(4:6, cell))
        distance = sqrt(sum(gap**2))
        a = max(forest%radius(node), boxes(7, cell))
        bound = max((a + forest%radius(node))/theta, a + forest%radius(node) + reach_max)
        opened = distance <= (a + bound)*(1.0_dp + slack)
        if (opened) return
      end do
    end function opened

    subroutine add_node(node, held)
      integer, intent(in) :: node
      logical, intent(in) :: held
      if (buffer%nodes == size(buffer%node, 2)) call grow(buffer%node, 2*buffer%nodes)
      buffer%nodes = buffer%nodes + 1
      buffer%node(:, buffer%nodes) = record_of(forest, node, held)
    end subroutine add_node

    subroutine add_particles(leaf)
      integer, intent(in) :: leaf
      integer :: k, m
      m = forest%count(leaf)
      if (buffer%particles + m > size(buffer%particle, 2)) &
        call grow(buffer%particle, 2*(buffer%particles + m))
      do k = forest%first(leaf), forest%first(leaf) + m - 1
        buffer%particles = buffer%particles + 1
        buffer%particle(:, buffer%particles) = [forest%px(k), forest%py(k), forest%pz(k), &
                                                forest%pmass(k), forest%psoft(k), forest%pzeta(k)]
      end do
    end subroutine add_particles

    subroutine grow_stack()
      integer, allocatable :: bigger(:)
      allocate (bigger(2*size(stack)))
      bigger(1:top) = stack(1:top)
      call move_alloc(bigger, stack)
    end subroutine grow_stack
  end subroutine select_records

  !> The record of one node (integers as reals are exact below 2^53; the
  !> prefix keeps its bits).
  function record_of(tree, node, held) result(record)
    type(gravity_tree_t), intent(in) :: tree
    integer, intent(in) :: node
    logical, intent(in) :: held
    real(dp) :: record(NODE_RECORD)
    record(R_LEVEL) = tree%level(node)
    record(R_PREFIX) = transfer(tree%prefix(node), 1.0_dp)
    record(R_COUNT) = tree%count(node)
    record(R_CHILDREN) = tree%child_count(node)
    record(R_HELD) = merge(1.0_dp, 0.0_dp, held)
    record(R_MOMENTS:R_MOMENTS + NMOMENTS - 1) = tree%moments(:, node)
    record(R_RADIUS) = tree%radius(node)
    record(R_REACH) = tree%reach(node)
  end function record_of

  !> The tree of this process: the top nodes, this process's cells (forest,
  !> every node held, its particles first in the slots) and the records
  !> received from the others (their cells' roots and what was opened below
  !> them), in (level, prefix) order, which is the one-process tree's
  !> breadth-first order.  The top nodes' moments and reach are combined
  !> from their children; their radius (a largest distance over particles of
  !> every process) comes later (top_radius_parts, set_top_radius).  Only
  !> this process's particles are wanted.
  subroutine assemble_tree(tree, forest, top, received, support, status, message)
    type(gravity_tree_t), intent(inout) :: tree
    type(gravity_tree_t), intent(in) :: forest
    type(top_tree_t), intent(inout) :: top
    type(record_buffer_t), intent(in) :: received
    real(dp), intent(in) :: support   !< the kernel's support in units of h
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    ! Per record: its source (1 top, 2 forest, 3 received), its index there,
    ! level and prefix; the first slot of a received leaf's particles.
    integer, allocatable :: source(:), item(:), levels(:), order(:), first_slot(:)
    integer(i8), allocatable :: prefixes(:)
    integer :: total, k, j, node, level, level_count, p, own, offset, stat, parent
    integer :: per_level(0:key_bits), level_first(0:key_bits + 1), fill(0:key_bits)
    real(dp) :: z(3), q(6), m

    status = SPH_OK
    message = ''
    own = forest%n
    total = top%count + forest%node_count + received%nodes
    allocate (source(total), item(total), levels(total), prefixes(total), order(total), &
              first_slot(received%nodes + 1), stat=stat)
    if (stat /= 0) then
      call set_error(status, message, SPH_ERR_MEMORY, 'gravity: cannot allocate the tree')
      return
    end if
    k = 0
    do j = 1, top%count
      k = k + 1
      source(k) = 1
      item(k) = j
      levels(k) = top%level(j)
      prefixes(k) = top%prefix(j)
    end do
    do j = 1, forest%node_count
      k = k + 1
      source(k) = 2
      item(k) = j
      levels(k) = forest%level(j)
      prefixes(k) = forest%prefix(j)
    end do
    ! Received leaves that are held bring their particles, in record order.
    offset = own
    do j = 1, received%nodes
      k = k + 1
      source(k) = 3
      item(k) = j
      levels(k) = nint(received%node(R_LEVEL, j))
      prefixes(k) = transfer(received%node(R_PREFIX, j), 1_i8)
      first_slot(j) = 0
      if (received%node(R_HELD, j) > 0.5_dp .and. nint(received%node(R_CHILDREN, j)) == 0) then
        first_slot(j) = offset + 1
        offset = offset + nint(received%node(R_COUNT, j))
      end if
    end do
    if (total == 0 .or. offset - own /= received%particles .or. &
        any(levels < 0 .or. levels > key_bits)) then
      call set_error(status, message, SPH_ERR_STATE, 'gravity: inconsistent tree records')
      return
    end if

    ! Sort by level (counting), then by prefix within each level (stable).
    per_level = 0
    do k = 1, total
      per_level(levels(k)) = per_level(levels(k)) + 1
    end do
    level_first(0) = 1
    do level = 0, key_bits
      level_first(level + 1) = level_first(level) + per_level(level)
    end do
    fill = level_first(0:key_bits)
    do k = 1, total
      order(fill(levels(k))) = k
      fill(levels(k)) = fill(levels(k)) + 1
    end do
    level_count = maxval(levels) + 1
    do level = 0, level_count - 1
      if (per_level(level) > 1) &
        call merge_sort(per_level(level), prefixes, &
                        order(level_first(level):level_first(level + 1) - 1))
    end do

    call ensure_nodes(tree, max(total, 1), status, message)
    if (status /= SPH_OK) return
    call allocate_particles(tree, offset, status, message)
    if (status /= SPH_OK) return
    tree%node_count = total
    tree%level_count = level_count
    if (allocated(tree%level_start)) deallocate (tree%level_start)
    allocate (tree%level_start(0:key_bits + 1))
    tree%level_start(0:key_bits + 1) = level_first
    do node = 1, total
      k = order(node)
      tree%level(node) = levels(k)
      tree%prefix(node) = prefixes(k)
      if (node > 1) then
        if (tree%level(node) == tree%level(node - 1) .and. &
            tree%prefix(node) == tree%prefix(node - 1)) then
          call set_error(status, message, SPH_ERR_STATE, 'gravity: a node sent twice')
          return
        end if
      end if
      j = item(k)
      select case (source(k))
      case (1)
        tree%count(node) = top%particles(j)
        tree%child_count(node) = top%children(j)
        tree%held(node) = .true.
        tree%first(node) = 0
        top%node(j) = node
      case (2)
        tree%count(node) = forest%count(j)
        tree%child_count(node) = forest%child_count(j)
        tree%held(node) = .true.
        tree%first(node) = forest%first(j)
        tree%moments(:, node) = forest%moments(:, j)
        tree%radius(node) = forest%radius(j)
        tree%reach(node) = forest%reach(j)
      case default
        tree%count(node) = nint(received%node(R_COUNT, j))
        tree%child_count(node) = nint(received%node(R_CHILDREN, j))
        tree%held(node) = received%node(R_HELD, j) > 0.5_dp
        tree%first(node) = first_slot(j)
        tree%moments(:, node) = received%node(R_MOMENTS:R_MOMENTS + NMOMENTS - 1, j)
        tree%radius(node) = received%node(R_RADIUS, j)
        tree%reach(node) = received%node(R_REACH, j)
      end select
    end do

    ! Parents: each level's nodes are sorted by prefix, so a child's parent
    ! (prefix / 8 one level up) is found by a walk along the level above.
    tree%child_first(1:total) = 0
    tree%parent(1:total) = 0
    block
      integer, allocatable :: found(:)
      allocate (found(total))
      found = 0
      do level = 1, level_count - 1
        p = tree%level_start(level - 1)
        do node = tree%level_start(level), tree%level_start(level + 1) - 1
          do while (p < tree%level_start(level))
            if (tree%prefix(p) >= ishft(tree%prefix(node), -3)) exit
            p = p + 1
          end do
          if (p >= tree%level_start(level)) exit
          if (tree%prefix(p) /= ishft(tree%prefix(node), -3)) cycle
          tree%parent(node) = p
          if (found(p) == 0) tree%child_first(p) = node
          found(p) = found(p) + 1
        end do
      end do
      do node = 1, total
        parent = tree%parent(node)
        if ((node > 1 .or. tree%level(node) /= 0) .and. parent == 0) exit
        if (tree%held(node) .and. tree%child_count(node) > 0 .and. &
            found(node) /= tree%child_count(node)) exit
        if (.not. tree%held(node) .and. found(node) /= 0) exit
      end do
      if (node <= total) then
        call set_error(status, message, SPH_ERR_STATE, &
                       'gravity: the tree records do not form a tree')
        return
      end if
    end block

    ! Particles: this process's first (wanted), then those received.
    do k = 1, own
      tree%px(k) = forest%px(k)
      tree%py(k) = forest%py(k)
      tree%pz(k) = forest%pz(k)
      tree%pmass(k) = forest%pmass(k)
      tree%psoft(k) = forest%psoft(k)
      tree%preach(k) = forest%preach(k)
      tree%pzeta(k) = forest%pzeta(k)
      tree%order(k) = forest%order(k)
      tree%pwanted(k) = .true.
    end do
    do j = 1, received%particles
      k = own + j
      tree%px(k) = received%particle(1, j)
      tree%py(k) = received%particle(2, j)
      tree%pz(k) = received%particle(3, j)
      tree%pmass(k) = received%particle(4, j)
      tree%psoft(k) = received%particle(5, j)
      ! The reach as sph_gravity_tree computes it.
      tree%preach(k) = support*received%particle(5, j)
      tree%pzeta(k) = received%particle(6, j)
      tree%order(k) = k
      tree%pwanted(k) = .false.
    end do

    ! The top nodes' moments and reach from their children, deepest first.
    do level = level_count - 1, 0, -1
      do j = 1, top%count
        if (top%level(j) /= level) cycle
        node = top%node(j)
        call combine_children(tree, node, m, z, q)
        tree%moments(1, node) = m
        tree%moments(2:4, node) = z
        tree%moments(5:10, node) = q
        tree%reach(node) = maxval(tree%reach(tree%child_first(node): &
                                             tree%child_first(node) + tree%child_count(node) - 1))
        tree%radius(node) = 0.0_dp
      end do
    end do
  end subroutine assemble_tree

  !> Per top node, the largest squared distance of this process's particles
  !> from its centre of mass (their largest over processes is the radius of
  !> sph_gravity_tree%node_moments).  The forest's slots are sorted by key,
  !> so a top node's particles here are one range of them.
  subroutine top_radius_parts(tree, forest, top, r2)
    type(gravity_tree_t), intent(in) :: tree, forest
    type(top_tree_t), intent(in) :: top
    real(dp), intent(out) :: r2(:)
    integer(i8), allocatable :: sorted(:)
    integer :: j, k, node, lo, hi
    allocate (sorted(forest%n))
    sorted(1:forest%n) = forest%keys(forest%order(1:forest%n))
    r2(1:top%count) = 0.0_dp
    !$omp parallel do schedule(dynamic, 4) private(node, lo, hi, k)
    do j = 1, top%count
      node = top%node(j)
      call prefix_range(sorted, top%level(j), top%prefix(j), lo, hi)
      do k = lo, hi
        r2(j) = max(r2(j), distance2(tree, k, tree%moments(2:4, node)))
      end do
    end do
    !$omp end parallel do
  end subroutine top_radius_parts

  !> How many of the received particles the walk summed directly (those of
  !> the received leaves on a wanted leaf's near list): what the opening
  !> test sent against what the walk needed.  After evaluate_tree.
  integer function received_particles_used(tree, own) result(used)
    type(gravity_tree_t), intent(in) :: tree
    integer, intent(in) :: own   !< this process's particles (the first slots)
    logical, allocatable :: needed(:)
    integer :: node, j, source
    allocate (needed(tree%node_count))
    needed = .false.
    do node = 1, tree%node_count
      if (tree%child_count(node) /= 0 .or. .not. tree%relevant(node)) cycle
      do j = tree%near_start(node), tree%near_start(node + 1) - 1
        source = abs(tree%near_list(j))
        if (tree%first(source) > own) needed(source) = .true.
      end do
    end do
    used = sum(tree%count(1:tree%node_count), mask=needed)
  end function received_particles_used

  !> The range lo..hi of `sorted` (keys in ascending order) under `prefix`
  !> at `level` (hi = lo - 1 if there are none).
  pure subroutine prefix_range(sorted, level, prefix, lo, hi)
    integer(i8), intent(in) :: sorted(:)
    integer, intent(in) :: level
    integer(i8), intent(in) :: prefix
    integer, intent(out) :: lo, hi
    integer :: shift
    shift = 3*(key_bits - level)
    ! The keys from prefix 0...0 to prefix 1...1 (no overflow at level 0).
    lo = first_above(ishft(prefix, shift) - 1_i8)
    hi = first_above(ior(ishft(prefix, shift), not(ishft(-1_i8, shift)))) - 1
  contains
    !> The first place whose key is above `key` (size + 1 if none).
    pure integer function first_above(key) result(left)
      integer(i8), intent(in) :: key
      integer :: right, middle
      left = 1
      right = size(sorted) + 1
      do while (left < right)
        middle = (left + right)/2
        if (sorted(middle) <= key) then
          left = middle + 1
        else
          right = middle
        end if
      end do
    end function first_above
  end subroutine prefix_range

  !> The top nodes' radii from the largest squared distances of all processes.
  subroutine set_top_radius(tree, top, r2)
    type(gravity_tree_t), intent(inout) :: tree
    type(top_tree_t), intent(in) :: top
    real(dp), intent(in) :: r2(:)
    integer :: j
    do j = 1, top%count
      tree%radius(top%node(j)) = sqrt(r2(j))
    end do
  end subroutine set_top_radius

  subroutine grow(array, columns)
    real(dp), allocatable, intent(inout) :: array(:, :)
    integer, intent(in) :: columns
    real(dp), allocatable :: bigger(:, :)
    allocate (bigger(size(array, 1), max(columns, 2*size(array, 2))))
    bigger(:, 1:size(array, 2)) = array
    call move_alloc(bigger, array)
  end subroutine grow
end module sph_gravity_let
