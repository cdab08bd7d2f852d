!> Self-gravity by a fast multipole method on an octree (Dehnen 2000, ApJ
!> 536, L39; 2002, J. Comput. Phys. 179, 27), with the kernel softening of
!> Price & Monaghan (2007, MNRAS 374, 1347) between particles closer than
!> the kernel support.
!>
!> * The tree: the particles sorted by their Morton keys over the bounding
!>   cube (ties by position, then index, so the order and every result are
!>   the same for any order of the particles in memory), split into octants
!>   breadth-first until a node holds at most `leaf_size` particles.  Each
!>   node carries its mass, centre of mass z, second moment
!>   Q_ij = sum m (x - z)_i (x - z)_j, radius r (the largest |x - z|) and
!>   the largest softening reach R h of its particles.
!> * The interactions: Dehnen's symmetric dual tree walk.  Two nodes A, B
!>   interact through their multipoles when (r_A + r_B) < theta |z_A - z_B|
!>   (theta the opening angle) and no particle pair between them can be
!>   closer than its softening reach; otherwise the larger node is split,
!>   and two leaves interact particle by particle.  Each particle pair is
!>   covered exactly once.
!> * The expansion (order p = 3): the field of B about z_A,
!>     Phi(z_A + s) = -G [C0 + C1.s + C2:ss/2 + C3:sss/6],
!>     C_n = M_B D_n(z_A - z_B) + Q_B : D_(n+2)(z_A - z_B) / 2   (n + 2 <= 3),
!>   D_n the n-th derivative tensor of 1/|R|, passed down the tree exactly
!>   (a cubic shifted to a child's centre is the same cubic).  Expanding
!>   about centres of mass with the same truncation for both nodes makes
!>   the force of A on B exactly minus that of B on A (Dehnen 2000), so
!>   total momentum is conserved to round-off.
!> * Determinism: every loop gathers (a node or particle sums only its own
!>   terms, in list order), and the walk's task split depends on the set
!>   alone (tasks split the nodes above a share of it), so the results are
!>   the same bits for any number of threads, and of MPI ranks
!>   (sph_gravity_mpi builds the same tree in parts).
!>
!> Softened pairs (Price & Monaghan 2007, eqs. 18 and 26) per unit G:
!>   a_a = -sum_b m_b [ (phi'(r, h_a) + phi'(r, h_b)) / 2
!>                    + (zeta_a/Omega_a dW/dr(r, h_a) + zeta_b/Omega_b dW/dr(r, h_b)) / 2 ] e_ab
!>   Phi_a = sum_b m_b (phi(r, h_a) + phi(r, h_b)) / 2   (the self term b = a included)
!> with the caller's zeta / Omega per particle (zero for a fixed softening).
!> Three dimensions, open boundaries.  All state lives in a
!> gravity_tree_t passed in; nothing is kept between calls in the module.
module sph_gravity_tree
  use sph_kinds, only: dp, i8
  use sph_errors, only: SPH_OK, SPH_ERR_INPUT, SPH_ERR_STATE, SPH_ERR_MEMORY, set_error
  use sph_kernels, only: kernel_is_valid, kernel_support, kernel_normalisation, kernel_shape_many
  use sph_softening, only: softened_shapes, softened_shapes_many
  use, intrinsic :: ieee_arithmetic, only: ieee_is_finite
  !$ use omp_lib, only: omp_get_max_threads, omp_get_thread_num
  implicit none
  private

  !> What one evaluation needs besides the particles.
  type, public :: gravity_settings_t
    integer :: kernel = 1                  !< kernel of the softening (sph_kernels id)
    real(dp) :: constant = 1.0_dp          !< G
    real(dp) :: opening_angle = 0.5_dp     !< theta; 0 sums every pair directly
  end type gravity_settings_t

  !> Counts of the last evaluation (for benchmarks and tests).
  type, public :: gravity_stats_t
    integer :: nodes = 0, leaves = 0
    integer(i8) :: multipole_interactions = 0   !< node-node pairs (each counted once)
    integer(i8) :: particle_interactions = 0    !< particle pairs summed directly (once each)
  end type gravity_stats_t

  !> A growable buffer of interaction pairs, one per thread.
  type :: pair_buffer_t
    integer :: far_count = 0, near_count = 0
    integer, allocatable :: far(:, :), near(:, :)
    !> A node the walk had to open but whose children are not held (0: none).
    integer :: missing = 0
  end type pair_buffer_t

  !> Source particles of one leaf's direct sums, gathered contiguously, and
  !> the per-source terms of one target (scratch).
  type :: source_list_t
    integer :: count = 0
    real(dp), allocatable :: x(:), y(:), z(:), mass(:)
    integer, allocatable :: slot(:)
    real(dp), allocatable :: tx(:), ty(:), tz(:), tp(:), r2(:)
    ! The pairs within softening reach of one target: positions in the
    ! list, and their r, q and kernel values.
    integer, allocatable :: close(:), flag(:)
    real(dp), allocatable :: r(:), qa(:), qb(:), phi_a(:), phi_b(:), f_a(:), f_b(:)
    real(dp), allocatable :: w(:), dw_a(:), dw_b(:)
    ! Per source: (R h)^2, h and zeta / Omega.
    real(dp), allocatable :: reach2(:), soft(:), zeta(:)
    ! The close sources gathered, and their terms.
    real(dp), allocatable :: cx(:), cy(:), cz(:), cmass(:), csoft(:), czeta(:)
    real(dp), allocatable :: ctx(:), cty(:), ctz(:), ctp(:)
  end type source_list_t

  !> The tree and its work arrays, kept by the caller between evaluations
  !> so that nothing is reallocated while N stays the same.
  type, public :: gravity_tree_t
    integer :: n = 0, node_count = 0, level_count = 0
    !> Particles of the whole set (the task split depends on it alone).
    integer :: total = 0
    !> Whether any particle of the whole set has a zeta / Omega term.
    logical :: zeta_terms = .false.
    ! Particles in tree order (slot k holds particle order(k)).
    integer, allocatable :: order(:)
    integer(i8), allocatable :: keys(:)
    integer, allocatable :: sort_buffer(:)
    real(dp), allocatable :: px(:), py(:), pz(:), pmass(:), psoft(:), preach(:), pzeta(:)
    ! Nodes in breadth-first order: parents before children, levels contiguous.
    integer, allocatable :: first(:), count(:), child_first(:), child_count(:), parent(:)
    integer, allocatable :: level_start(:)       !< nodes of level l: level_start(l) ..
    !> Each node's level and Morton prefix (its key's leading 3 level bits):
    !> nodes in breadth-first order are sorted by (level, prefix).
    integer, allocatable :: level(:)
    integer(i8), allocatable :: prefix(:)
    !> Whether a node's children (internal) or particles (leaf) are here: a
    !> process's tree holds only the parts of other processes' nodes that
    !> its walk opens (sph_gravity_mpi); every node of a whole tree.
    logical, allocatable :: held(:)
    real(dp), allocatable :: moments(:, :)       !< M, z(3), Q(6)
    real(dp), allocatable :: radius(:), reach(:)
    real(dp), allocatable :: field(:, :)         !< C0, C1(3), C2(6), C3(10)
    ! Interactions per node (compressed rows): multipole sources of each
    ! node, direct-summation leaves of each leaf (negative: softened pairs).
    integer, allocatable :: far_start(:), far_list(:), near_start(:), near_list(:)
    integer, allocatable :: fill(:)
    !> Nodes holding a particle whose field is wanted (all without `wanted`):
    !> the walk skips pairs of two others, the fields are summed for these.
    logical, allocatable :: relevant(:)
    !> Per slot: whether its particle's field is wanted.
    logical, allocatable :: pwanted(:)
    ! The walk's tasks and where each one's pairs went.
    integer, allocatable :: tasks(:, :), task_thread(:), task_far(:, :), task_near(:, :)
    type(pair_buffer_t), allocatable :: buffers(:)
  end type gravity_tree_t

  public :: compute_gravity
  ! The parts of compute_gravity, for a tree over several processes
  ! (sph_gravity_let, sph_gravity_mpi).
  public :: bounding_cube, gravity_keys, build_forest, allocate_particles, ensure_nodes, &
            combine_children, distance2, mark_relevant, evaluate_tree, task_threshold

  !> Largest number of particles in a leaf: measured fastest among 6-32 (1e5
  !> particles, uniform and Plummer spheres, theta 0.5; 12 took 1.1-1.25 times
  !> as long, 6 1.6 times).
  integer, parameter, public :: leaf_size = 24
  !> Morton bits per axis (3 x 21 = 63 bits).
  integer, parameter, public :: key_bits = 21
  !> The walk's tasks split only nodes of more than 1/target_tasks of the
  !> whole set, and of more than task_floor particles (so that small sets
  !> still get parallel tasks): the split and the lists depend on the set
  !> alone, not on the thread count.
  integer, parameter :: target_tasks = 512, task_floor = 8*leaf_size
  !> Components of the moments and of the local field.
  integer, parameter, public :: M_MASS = 1, M_CENTRE = 2, M_QUAD = 5, NMOMENTS = 10
  integer, parameter :: NFIELD = 20

contains

  !> Gravitational acceleration `acc` (3, n) and potential `potential` (n)
  !> per unit mass of the particles x (3, n) with masses `mass`, softening
  !> lengths `softening` (h of the kernel) and zeta/Omega terms
  !> `zeta_over_omega` (zero for a fixed softening).  Overwrites acc and
  !> potential.  With `wanted`, only the particles where it holds get their
  !> field (the others zero), the same bits as without it: the walk leaves
  !> out exactly the pairs of nodes that hold no wanted particle, which no
  !> wanted field sums, and keeps the others in their order (what a rank's
  !> walk of the distributed tree rests on, sph_gravity_mpi).
  subroutine compute_gravity(tree, settings, n, x, mass, softening, zeta_over_omega, acc, &
                             potential, stats, status, message, wanted)
    type(gravity_tree_t), intent(inout) :: tree
    type(gravity_settings_t), intent(in) :: settings
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :), mass(:), softening(:), zeta_over_omega(:)
    real(dp), intent(out) :: acc(:, :), potential(:)
    type(gravity_stats_t), intent(out) :: stats
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    logical, intent(in), optional :: wanted(:)
    real(dp) :: lower(3), side

    status = SPH_OK
    message = ''
    if (.not. kernel_is_valid(settings%kernel)) then
      call set_error(status, message, SPH_ERR_INPUT, 'gravity: unknown kernel id')
      return
    end if
    if (.not. (ieee_is_finite(settings%opening_angle) .and. settings%opening_angle >= 0.0_dp &
               .and. settings%opening_angle < 1.0_dp)) then
      call set_error(status, message, SPH_ERR_INPUT, 'gravity: opening angle must be in [0, 1)')
      return
    end if
    if (n < 1) then
      call set_error(status, message, SPH_ERR_INPUT, 'gravity: need at least one particle')
      return
    end if
    if (present(wanted)) then
      if (size(wanted) < n) then
        call set_error(status, message, SPH_ERR_INPUT, 'gravity: `wanted` is shorter than n')
        return
      end if
    end if
    call bounding_cube(n, x, lower, side, status, message)
    if (status /= SPH_OK) return
    call build_forest(tree, settings, n, x, mass, softening, zeta_over_omega, lower, side, &
                      [0], [0_i8], status, message)
    if (status /= SPH_OK) return
    tree%total = n
    tree%zeta_terms = any(zeta_over_omega(1:n) /= 0.0_dp)
    call mark_wanted(tree, wanted)
    call evaluate_tree(tree, settings, acc, potential, status, message)
    if (status /= SPH_OK) return
    stats%nodes = tree%node_count
    stats%leaves = count(tree%child_count(1:tree%node_count) == 0)
    stats%multipole_interactions = int(tree%far_start(tree%node_count + 1) - 1, i8)/2
    stats%particle_interactions = direct_pairs(tree)
  end subroutine compute_gravity

  ! ------------------------------------------------------------------ build

  subroutine allocate_particles(tree, n, status, message)
    type(gravity_tree_t), intent(inout) :: tree
    integer, intent(in) :: n
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: stat
    status = SPH_OK
    message = ''
    tree%n = n
    if (allocated(tree%order)) then
      if (size(tree%order) >= n) return
      deallocate (tree%order, tree%keys, tree%sort_buffer, tree%px, tree%py, tree%pz, &
                  tree%pmass, tree%psoft, tree%preach, tree%pzeta, tree%pwanted)
    end if
    allocate (tree%order(n), tree%keys(n), tree%sort_buffer(n), tree%px(n), tree%py(n), &
              tree%pz(n), tree%pmass(n), tree%psoft(n), tree%preach(n), tree%pzeta(n), &
              tree%pwanted(n), stat=stat)
    if (stat /= 0) then
      call set_error(status, message, SPH_ERR_MEMORY, 'gravity: cannot allocate the tree')
      return
    end if
  end subroutine allocate_particles

  !> The cube of the keys: the lowest corner and the largest extent of the
  !> particles (min and max are exact, so processes that reduce their parts
  !> get the same cube as one process with the whole set).
  subroutine bounding_cube(n, x, lower, side, status, message)
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :)
    real(dp), intent(out) :: lower(3), side
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: axis
    status = SPH_OK
    message = ''
    if (.not. all(ieee_is_finite(x(1:3, 1:n)))) then
      call set_error(status, message, SPH_ERR_STATE, 'gravity: a position is not finite')
      return
    end if
    side = 0.0_dp
    do axis = 1, 3
      lower(axis) = minval(x(axis, 1:n))
      side = max(side, maxval(x(axis, 1:n)) - lower(axis))
    end do
  end subroutine bounding_cube

  !> Morton keys of x (3, n) over the cube (lower, side): 21 bits per axis.
  subroutine gravity_keys(n, x, lower, side, keys)
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :), lower(3), side
    integer(i8), intent(out) :: keys(:)
    real(dp) :: scale, cells
    integer :: a, axis
    integer(i8) :: cell(3)
    cells = 2.0_dp**key_bits
    scale = 0.0_dp
    if (side > 0.0_dp) scale = cells/side
    !$omp parallel do schedule(static) private(cell, axis)
    do a = 1, n
      do axis = 1, 3
        cell(axis) = int(min((x(axis, a) - lower(axis))*scale, cells - 1.0_dp), i8)
      end do
      keys(a) = ior(spread_bits(cell(1)), ior(ishft(spread_bits(cell(2)), 1), &
                                              ishft(spread_bits(cell(3)), 2)))
    end do
    !$omp end parallel do
  end subroutine gravity_keys

  !> The tree of the particles under the given roots: nodes (level, Morton
  !> prefix) sorted by key, which together hold every particle (one root,
  !> level 0 and prefix 0, for a whole tree; a process's top cells for
  !> sph_gravity_mpi).  Keys over the cube (lower, side); the particles
  !> sorted by (key, position, ids or else index), so the order does not
  !> depend on the order in memory.  Every node is held; the moments are
  !> computed.  Leaves tree%total and tree%zeta_terms to the caller.
  subroutine build_forest(tree, settings, n, x, mass, softening, zeta_over_omega, lower, side, &
                          root_level, root_prefix, status, message, ids)
    type(gravity_tree_t), intent(inout) :: tree
    type(gravity_settings_t), intent(in) :: settings
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :), mass(:), softening(:), zeta_over_omega(:), lower(3), side
    integer, intent(in) :: root_level(:)
    integer(i8), intent(in) :: root_prefix(:)
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer(i8), intent(in), optional :: ids(:)
    integer, allocatable :: root_first(:), root_count(:)
    integer :: k, r, next
    call allocate_particles(tree, n, status, message)
    if (status /= SPH_OK) return
    if (.not. all(ieee_is_finite(x(1:3, 1:n)))) then
      call set_error(status, message, SPH_ERR_STATE, 'gravity: a position is not finite')
      return
    end if
    call gravity_keys(n, x, lower, side, tree%keys)
    do k = 1, n
      tree%order(k) = k
    end do
    if (present(ids)) then
      call merge_sort(n, tree%keys, x, tree%order, tree%sort_buffer, ids)
    else
      call merge_sort(n, tree%keys, x, tree%order, tree%sort_buffer)
    end if
    call gather_particles(tree, settings, n, x, mass, softening, zeta_over_omega)
    ! Each root's slots: the keys under its prefix (roots in key order).
    allocate (root_first(size(root_level)), root_count(size(root_level)))
    next = 1
    do r = 1, size(root_level)
      root_first(r) = next
      do while (next <= n)
        if (ishft(tree%keys(tree%order(next)), -3*(key_bits - root_level(r))) /= &
            root_prefix(r)) exit
        next = next + 1
      end do
      root_count(r) = next - root_first(r)
      if (root_count(r) == 0) then
        call set_error(status, message, SPH_ERR_STATE, 'gravity: a top cell holds no particle')
        return
      end if
    end do
    if (next /= n + 1) then
      call set_error(status, message, SPH_ERR_STATE, &
                     'gravity: a particle lies in none of the top cells')
      return
    end if
    call build_nodes(tree, root_level, root_prefix, root_first, root_count, status, message)
    if (status /= SPH_OK) return
    call node_moments(tree)
  end subroutine build_forest

  !> The 21 low bits of v moved to bits 0, 3, 6, ... (Morton interleave).
  pure integer(i8) function spread_bits(v) result(w)
    integer(i8), intent(in) :: v
    w = iand(v, int(z'1FFFFF', i8))
    w = iand(ior(w, ishft(w, 32)), int(z'1F00000000FFFF', i8))
    w = iand(ior(w, ishft(w, 16)), int(z'1F0000FF0000FF', i8))
    w = iand(ior(w, ishft(w, 8)), int(z'100F00F00F00F00F', i8))
    w = iand(ior(w, ishft(w, 4)), int(z'10C30C30C30C30C3', i8))
    w = iand(ior(w, ishft(w, 2)), int(z'1249249249249249', i8))
  end function spread_bits

  !> Stable bottom-up merge sort of order(1:n) by (key, x, y, z, ids or
  !> else index).
  subroutine merge_sort(n, keys, x, order, buffer, ids)
    integer, intent(in) :: n
    integer(i8), intent(in) :: keys(:)
    real(dp), intent(in) :: x(:, :)
    integer, intent(inout) :: order(:), buffer(:)
    integer(i8), intent(in), optional :: ids(:)
    integer :: width, first, middle, last, left, right, k
    width = 1
    do while (width < n)
      !$omp parallel do schedule(static) private(middle, last, left, right, k)
      do first = 1, n, 2*width
        middle = min(first + width, n + 1)
        last = min(first + 2*width, n + 1)
        left = first
        right = middle
        do k = first, last - 1
          if (left < middle) then
            if (right >= last) then
              buffer(k) = order(left)
              left = left + 1
            else if (.not. before(order(right), order(left))) then
              buffer(k) = order(left)
              left = left + 1
            else
              buffer(k) = order(right)
              right = right + 1
            end if
          else
            buffer(k) = order(right)
            right = right + 1
          end if
        end do
      end do
      !$omp end parallel do
      order(1:n) = buffer(1:n)
      width = 2*width
    end do
  contains
    pure logical function before(a, b)
      integer, intent(in) :: a, b
      integer :: axis
      if (keys(a) /= keys(b)) then
        before = keys(a) < keys(b)
        return
      end if
      do axis = 1, 3
        if (x(axis, a) /= x(axis, b)) then
          before = x(axis, a) < x(axis, b)
          return
        end if
      end do
      if (present(ids)) then
        before = ids(a) < ids(b)
      else
        before = a < b
      end if
    end function before
  end subroutine merge_sort

  subroutine gather_particles(tree, settings, n, x, mass, softening, zeta_over_omega)
    type(gravity_tree_t), intent(inout) :: tree
    type(gravity_settings_t), intent(in) :: settings
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :), mass(:), softening(:), zeta_over_omega(:)
    real(dp) :: support
    integer :: k, a
    support = kernel_support(settings%kernel)
    !$omp parallel do schedule(static) private(a)
    do k = 1, n
      a = tree%order(k)
      tree%px(k) = x(1, a)
      tree%py(k) = x(2, a)
      tree%pz(k) = x(3, a)
      tree%pmass(k) = mass(a)
      tree%psoft(k) = softening(a)
      tree%preach(k) = support*softening(a)
      tree%pzeta(k) = zeta_over_omega(a)
    end do
    !$omp end parallel do
  end subroutine gather_particles

  !> Nodes breadth-first from the roots (in key order, slot ranges given):
  !> a node of more than leaf_size particles gets one child per non-empty
  !> octant of the next key level (contiguous slot ranges, since the keys are
  !> sorted).  Level by level, the children of the last level merged with
  !> the roots of this one by their first slot: each level is in prefix
  !> order, and a node's children are contiguous.
  subroutine build_nodes(tree, root_level, root_prefix, root_first, root_count, status, message)
    type(gravity_tree_t), intent(inout) :: tree
    integer, intent(in) :: root_level(:), root_first(:), root_count(:)
    integer(i8), intent(in) :: root_prefix(:)
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: node, level, octant, shift, hi, k, child_start, capacity, last_level
    integer :: parents_first, parents_last, fresh, r, c, roots_left
    ! Children of the last level before they are merged: first, count, prefix, parent.
    integer, allocatable :: child_first(:), child_count(:), child_parent(:)
    integer(i8), allocatable :: child_prefix(:)

    status = SPH_OK
    message = ''
    capacity = max(16, 2*(tree%n/leaf_size) + 16 + 2*size(root_level))
    call ensure_nodes(tree, capacity, status, message)
    if (status /= SPH_OK) return
    if (allocated(tree%level_start)) deallocate (tree%level_start)
    allocate (tree%level_start(0:key_bits + 1))
    allocate (child_first(64), child_count(64), child_parent(64), child_prefix(64))
    tree%node_count = 0
    parents_first = 1
    parents_last = 0
    roots_left = size(root_level)
    last_level = -1
    do level = 0, key_bits
      tree%level_start(level) = tree%node_count + 1
      ! The children of the nodes of the last level.
      fresh = 0
      do node = parents_first, parents_last
        if (tree%count(node) <= leaf_size .or. level - 1 >= key_bits) cycle
        ! Octant digit of the parent's level: key bits 3 (key_bits - level) + (0..2).
        shift = 3*(key_bits - level)
        child_start = tree%first(node)
        hi = tree%first(node) + tree%count(node) - 1
        do octant = 0, 7
          ! The slots of this octant end before the first key whose digit exceeds it.
          k = upper_bound(child_start, hi, shift, octant)
          if (k > child_start) then
            if (fresh == size(child_first)) call grow_children()
            fresh = fresh + 1
            child_first(fresh) = child_start
            child_count(fresh) = k - child_start
            child_prefix(fresh) = ior(ishft(tree%prefix(node), 3), int(octant, i8))
            child_parent(fresh) = node
            child_start = k
          end if
        end do
      end do
      ! Merge them with the roots of this level, by first slot.
      c = 1
      do r = 1, size(root_level)
        if (root_level(r) /= level) cycle
        do while (c <= fresh)
          if (child_first(c) > root_first(r)) exit
          call add_node(child_first(c), child_count(c), child_prefix(c), child_parent(c))
          if (status /= SPH_OK) return
          c = c + 1
        end do
        call add_node(root_first(r), root_count(r), root_prefix(r), 0)
        if (status /= SPH_OK) return
        roots_left = roots_left - 1
      end do
      do while (c <= fresh)
        call add_node(child_first(c), child_count(c), child_prefix(c), child_parent(c))
        if (status /= SPH_OK) return
        c = c + 1
      end do
      parents_first = tree%level_start(level)
      parents_last = tree%node_count
      if (parents_last >= parents_first) last_level = level
      if (parents_last < parents_first .and. roots_left == 0) exit
    end do
    tree%level_count = last_level + 1
    tree%level_start(tree%level_count:) = tree%node_count + 1
    tree%held(1:tree%node_count) = .true.

  contains

    !> A node at this level, and its place among its parent's children.
    subroutine add_node(first, count, prefix, parent)
      integer, intent(in) :: first, count, parent
      integer(i8), intent(in) :: prefix
      if (tree%node_count + 1 > size(tree%first)) then
        call ensure_nodes(tree, 2*size(tree%first), status, message)
        if (status /= SPH_OK) return
      end if
      tree%node_count = tree%node_count + 1
      tree%first(tree%node_count) = first
      tree%count(tree%node_count) = count
      tree%prefix(tree%node_count) = prefix
      tree%level(tree%node_count) = level
      tree%parent(tree%node_count) = parent
      tree%child_first(tree%node_count) = 0
      tree%child_count(tree%node_count) = 0
      if (parent > 0) then
        if (tree%child_count(parent) == 0) tree%child_first(parent) = tree%node_count
        tree%child_count(parent) = tree%child_count(parent) + 1
      end if
    end subroutine add_node

    !> First slot in lo..hi whose octant digit is above `digit` (hi + 1 if none).
    integer function upper_bound(lo, hi, shift, digit) result(k)
      integer, intent(in) :: lo, hi, shift, digit
      integer :: left, right, middle
      left = lo
      right = hi + 1
      do while (left < right)
        middle = (left + right)/2
        if (iand(ishft(tree%keys(tree%order(middle)), -shift), 7_i8) <= digit) then
          left = middle + 1
        else
          right = middle
        end if
      end do
      k = left
    end function upper_bound

    subroutine grow_children()
      integer, allocatable :: copy(:)
      integer(i8), allocatable :: copy8(:)
      allocate (copy(2*fresh))
      copy(1:fresh) = child_first(1:fresh)
      call move_alloc(copy, child_first)
      allocate (copy(2*fresh))
      copy(1:fresh) = child_count(1:fresh)
      call move_alloc(copy, child_count)
      allocate (copy(2*fresh))
      copy(1:fresh) = child_parent(1:fresh)
      call move_alloc(copy, child_parent)
      allocate (copy8(2*fresh))
      copy8(1:fresh) = child_prefix(1:fresh)
      call move_alloc(copy8, child_prefix)
    end subroutine grow_children
  end subroutine build_nodes

  !> Room for `capacity` nodes, keeping the first node_count.
  subroutine ensure_nodes(tree, capacity, status, message)
    type(gravity_tree_t), intent(inout) :: tree
    integer, intent(in) :: capacity
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: keep, stat
    status = SPH_OK
    message = ''
    if (allocated(tree%first)) then
      if (size(tree%first) >= capacity) return
    end if
    keep = tree%node_count
    call grow_int(tree%first)
    call grow_int(tree%count)
    call grow_int(tree%child_first)
    call grow_int(tree%child_count)
    call grow_int(tree%parent)
    call grow_int(tree%level)
    call grow_int8(tree%prefix)
    call grow_logical(tree%held)
    call grow_real2(tree%moments, NMOMENTS)
    call grow_real2(tree%field, NFIELD)
    call grow_real(tree%radius)
    call grow_real(tree%reach)
    if (allocated(tree%far_start)) deallocate (tree%far_start, tree%near_start, tree%fill)
    allocate (tree%far_start(capacity + 1), tree%near_start(capacity + 1), &
              tree%fill(capacity), stat=stat)
    if (stat /= 0) call set_error(status, message, SPH_ERR_MEMORY, &
                                  'gravity: cannot allocate the tree nodes')
  contains
    subroutine grow_int(array)
      integer, allocatable, intent(inout) :: array(:)
      integer, allocatable :: copy(:)
      allocate (copy(capacity))
      if (allocated(array) .and. keep > 0) copy(1:keep) = array(1:keep)
      call move_alloc(copy, array)
    end subroutine grow_int
    subroutine grow_real(array)
      real(dp), allocatable, intent(inout) :: array(:)
      real(dp), allocatable :: copy(:)
      allocate (copy(capacity))
      if (allocated(array) .and. keep > 0) copy(1:keep) = array(1:keep)
      call move_alloc(copy, array)
    end subroutine grow_real
    subroutine grow_int8(array)
      integer(i8), allocatable, intent(inout) :: array(:)
      integer(i8), allocatable :: copy(:)
      allocate (copy(capacity))
      if (allocated(array) .and. keep > 0) copy(1:keep) = array(1:keep)
      call move_alloc(copy, array)
    end subroutine grow_int8
    subroutine grow_logical(array)
      logical, allocatable, intent(inout) :: array(:)
      logical, allocatable :: copy(:)
      allocate (copy(capacity))
      if (allocated(array) .and. keep > 0) copy(1:keep) = array(1:keep)
      call move_alloc(copy, array)
    end subroutine grow_logical
    subroutine grow_real2(array, rows)
      real(dp), allocatable, intent(inout) :: array(:, :)
      integer, intent(in) :: rows
      real(dp), allocatable :: copy(:, :)
      allocate (copy(rows, capacity))
      if (allocated(array) .and. keep > 0) copy(:, 1:keep) = array(:, 1:keep)
      call move_alloc(copy, array)
    end subroutine grow_real2
  end subroutine ensure_nodes

  !> Mass, centre of mass, second moment, radius and softening reach of
  !> every node, deepest level first (children before parents).
  subroutine node_moments(tree)
    type(gravity_tree_t), intent(inout) :: tree
    integer :: level, node, k
    real(dp) :: m, z(3), d(3), q(6), r2, reach
    do level = tree%level_count - 1, 0, -1
      !$omp parallel do schedule(dynamic, 16) private(k, m, z, d, q, r2, reach)
      do node = tree%level_start(level), tree%level_start(level + 1) - 1
        if (tree%child_count(node) == 0) then
          m = 0.0_dp
          z = 0.0_dp
          do k = tree%first(node), tree%first(node) + tree%count(node) - 1
            m = m + tree%pmass(k)
            z = z + tree%pmass(k)*[tree%px(k), tree%py(k), tree%pz(k)]
          end do
          z = z/m
          q = 0.0_dp
          do k = tree%first(node), tree%first(node) + tree%count(node) - 1
            d = [tree%px(k), tree%py(k), tree%pz(k)] - z
            q = q + tree%pmass(k)*[d(1)*d(1), d(1)*d(2), d(1)*d(3), d(2)*d(2), d(2)*d(3), &
                                   d(3)*d(3)]
          end do
        else
          call combine_children(tree, node, m, z, q)
        end if
        ! The exact radius about z and the largest softening reach.
        r2 = 0.0_dp
        reach = 0.0_dp
        do k = tree%first(node), tree%first(node) + tree%count(node) - 1
          r2 = max(r2, distance2(tree, k, z))
          reach = max(reach, tree%preach(k))
        end do
        tree%moments(M_MASS, node) = m
        tree%moments(M_CENTRE:M_CENTRE + 2, node) = z
        tree%moments(M_QUAD:M_QUAD + 5, node) = q
        tree%radius(node) = sqrt(r2)
        tree%reach(node) = reach
      end do
      !$omp end parallel do
    end do
  end subroutine node_moments

  !> Mass, centre of mass and second moment of an internal node from those
  !> of its children, in child order.
  pure subroutine combine_children(tree, node, m, z, q)
    type(gravity_tree_t), intent(in) :: tree
    integer, intent(in) :: node
    real(dp), intent(out) :: m, z(3), q(6)
    real(dp) :: d(3)
    integer :: c
    m = 0.0_dp
    z = 0.0_dp
    do c = tree%child_first(node), tree%child_first(node) + tree%child_count(node) - 1
      m = m + tree%moments(M_MASS, c)
      z = z + tree%moments(M_MASS, c)*tree%moments(M_CENTRE:M_CENTRE + 2, c)
    end do
    z = z/m
    ! Parallel axes: Q = sum_c [Q_c + M_c d_c d_c^T], d_c = z_c - z.
    q = 0.0_dp
    do c = tree%child_first(node), tree%child_first(node) + tree%child_count(node) - 1
      d = tree%moments(M_CENTRE:M_CENTRE + 2, c) - z
      q = q + tree%moments(M_QUAD:M_QUAD + 5, c) + tree%moments(M_MASS, c)* &
          [d(1)*d(1), d(1)*d(2), d(1)*d(3), d(2)*d(2), d(2)*d(3), d(3)*d(3)]
    end do
  end subroutine combine_children

  !> Squared distance of slot k from the point z (a node's radius is the
  !> largest over its particles, in any order: processes reduce their parts).
  pure real(dp) function distance2(tree, k, z)
    type(gravity_tree_t), intent(in) :: tree
    integer, intent(in) :: k
    real(dp), intent(in) :: z(3)
    distance2 = (tree%px(k) - z(1))**2 + (tree%py(k) - z(2))**2 + (tree%pz(k) - z(3))**2
  end function distance2

  !> tree%pwanted from `wanted` (every slot without it), then tree%relevant.
  subroutine mark_wanted(tree, wanted)
    type(gravity_tree_t), intent(inout) :: tree
    logical, intent(in), optional :: wanted(:)
    integer :: k
    if (present(wanted)) then
      !$omp parallel do schedule(static)
      do k = 1, tree%n
        tree%pwanted(k) = wanted(tree%order(k))
      end do
      !$omp end parallel do
    else
      tree%pwanted(1:tree%n) = .true.
    end if
    call mark_relevant(tree)
  end subroutine mark_wanted

  !> tree%relevant: the held nodes holding a slot where tree%pwanted holds
  !> (children before parents).
  subroutine mark_relevant(tree)
    type(gravity_tree_t), intent(inout) :: tree
    integer :: level, node
    if (allocated(tree%relevant)) then
      if (size(tree%relevant) < tree%node_count) deallocate (tree%relevant)
    end if
    if (.not. allocated(tree%relevant)) allocate (tree%relevant(size(tree%first)))
    if (all(tree%pwanted(1:tree%n)) .and. all(tree%held(1:tree%node_count))) then
      tree%relevant(1:tree%node_count) = .true.
      return
    end if
    do level = tree%level_count - 1, 0, -1
      !$omp parallel do schedule(static)
      do node = tree%level_start(level), tree%level_start(level + 1) - 1
        if (.not. tree%held(node)) then
          tree%relevant(node) = .false.
        else if (tree%child_count(node) == 0) then
          tree%relevant(node) = any(tree%pwanted(tree%first(node): &
                                                 tree%first(node) + tree%count(node) - 1))
        else
          tree%relevant(node) = any(tree%relevant(tree%child_first(node): &
                                                  tree%child_first(node) + &
                                                  tree%child_count(node) - 1))
        end if
      end do
      !$omp end parallel do
    end do
  end subroutine mark_relevant

  !> The field of every slot where tree%pwanted holds (acc and potential
  !> indexed by tree%order; the others zero) from a tree whose nodes,
  !> moments, tree%total and tree%zeta_terms are set: the walk, the
  !> multipole fields, their passage down the tree and the leaves' sums.
  subroutine evaluate_tree(tree, settings, acc, potential, status, message)
    type(gravity_tree_t), intent(inout) :: tree
    type(gravity_settings_t), intent(in) :: settings
    real(dp), intent(out) :: acc(:, :), potential(:)
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    call walk(tree, settings%opening_angle, status, message)
    if (status /= SPH_OK) return
    call check_sources(tree, status, message)
    if (status /= SPH_OK) return
    call multipole_fields(tree)
    call pass_fields_down(tree)
    call leaf_fields(tree, settings, acc, potential)
  end subroutine evaluate_tree

  !> Every leaf whose particles a wanted field sums directly must hold them.
  subroutine check_sources(tree, status, message)
    type(gravity_tree_t), intent(in) :: tree
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: node, j, absent
    status = SPH_OK
    message = ''
    absent = 0
    !$omp parallel do schedule(static) private(j) reduction(max:absent)
    do node = 1, tree%node_count
      if (tree%child_count(node) /= 0 .or. .not. tree%relevant(node)) cycle
      do j = tree%near_start(node), tree%near_start(node + 1) - 1
        if (.not. tree%held(abs(tree%near_list(j)))) absent = max(absent, abs(tree%near_list(j)))
      end do
    end do
    !$omp end parallel do
    if (absent /= 0) call missing_node(tree, absent, status, message)
  end subroutine check_sources

  !> The error of a walk that needs a node another process did not send
  !> (a flaw of the selection in sph_gravity_mpi, never of the input).
  subroutine missing_node(tree, node, status, message)
    type(gravity_tree_t), intent(in) :: tree
    integer, intent(in) :: node
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    character(len=64) :: where
    write (where, '(a, i0, a, i0)') 'level ', tree%level(node), ', prefix ', tree%prefix(node)
    call set_error(status, message, SPH_ERR_STATE, 'gravity: the walk needs the contents of '// &
                   'a node that its process does not hold ('//trim(where)//')')
  end subroutine missing_node

  ! ------------------------------------------------------------------ walk

  !> The walk's first tasks split the nodes of more than this many particles
  !> of a set of `total`: every process holds these nodes (sph_gravity_mpi).
  pure integer function task_threshold(total)
    integer, intent(in) :: total
    task_threshold = max(task_floor, total/target_tasks)
  end function task_threshold

  !> The symmetric dual tree walk from (root, root): tasks expanded
  !> breadth-first while the node they split holds more than a fixed share
  !> of the whole set (so the split depends on the set alone, not on the
  !> thread count nor on which process walks: the nodes it splits are the top
  !> nodes every process holds), then each task walked in parallel into the
  !> buffer of its thread; the pairs are then sorted into per-node rows in
  !> task order.
  subroutine walk(tree, theta, status, message)
    type(gravity_tree_t), intent(inout) :: tree
    real(dp), intent(in) :: theta
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: ntasks, task, thread, threads, t, k, a, b, far_total, near_total, stat, threshold
    integer, allocatable :: next(:, :)
    integer :: nnext, missing
    logical :: expanded
    type(pair_buffer_t) :: prefix
    type(pair_buffer_t), allocatable :: buffers(:)

    status = SPH_OK
    message = ''
    threshold = task_threshold(tree%total)
    ! Breadth-first expansion of the first tasks; what they resolve on the
    ! way goes to `prefix`, the tasks that split no node above the threshold
    ! stay as they are.
    if (allocated(tree%tasks)) deallocate (tree%tasks)
    allocate (tree%tasks(2, 1))
    tree%tasks(:, 1) = [1, 1]
    ntasks = 1
    call reset_buffer(prefix)
    expanded = .true.
    do while (expanded)
      expanded = .false.
      ! A self task has at most 36 child tasks, a pair at most 8.
      allocate (next(2, 36*ntasks))
      nnext = 0
      do task = 1, ntasks
        call expand(tree%tasks(1, task), tree%tasks(2, task))
      end do
      call move_alloc(next, tree%tasks)
      ntasks = nnext
    end do
    if (prefix%missing /= 0) then
      call missing_node(tree, prefix%missing, status, message)
      return
    end if

    if (allocated(tree%task_thread)) deallocate (tree%task_thread, tree%task_far, tree%task_near)
    allocate (tree%task_thread(max(ntasks, 1)), tree%task_far(2, max(ntasks, 1)), &
              tree%task_near(2, max(ntasks, 1)))
    ! The buffers leave the tree while the tasks fill them (no aliasing of
    ! the tree that walk_task reads).
    call move_alloc(tree%buffers, buffers)
    threads = 1
    !$ threads = omp_get_max_threads()
    if (allocated(buffers)) then
      if (size(buffers) < threads) deallocate (buffers)
    end if
    if (.not. allocated(buffers)) allocate (buffers(0:threads - 1))
    do t = lbound(buffers, 1), ubound(buffers, 1)
      call reset_buffer(buffers(t))
    end do
    !$omp parallel default(shared) private(thread)
    thread = 0
    !$ thread = omp_get_thread_num()
    !$omp do schedule(dynamic, 1)
    do task = 1, ntasks
      tree%task_thread(task) = thread
      tree%task_far(1, task) = buffers(thread)%far_count + 1
      tree%task_near(1, task) = buffers(thread)%near_count + 1
      if (tree%relevant(tree%tasks(1, task)) .or. tree%relevant(tree%tasks(2, task))) &
        call walk_task(tree, theta, tree%tasks(1, task), tree%tasks(2, task), buffers(thread))
      tree%task_far(2, task) = buffers(thread)%far_count
      tree%task_near(2, task) = buffers(thread)%near_count
    end do
    !$omp end do
    !$omp end parallel

    ! Rows per node: count, prefix sums, fill in the order prefix, tasks.
    tree%far_start(1:tree%node_count + 1) = 0
    tree%near_start(1:tree%node_count + 1) = 0
    call count_pairs(prefix, 1, prefix%far_count, 1, prefix%near_count)
    do task = 1, ntasks
      t = tree%task_thread(task)
      call count_pairs(buffers(t), tree%task_far(1, task), tree%task_far(2, task), &
                       tree%task_near(1, task), tree%task_near(2, task))
    end do
    far_total = 0
    near_total = 0
    do k = 1, tree%node_count
      a = tree%far_start(k)
      tree%far_start(k) = far_total + 1
      far_total = far_total + a
      b = tree%near_start(k)
      tree%near_start(k) = near_total + 1
      near_total = near_total + b
    end do
    tree%far_start(tree%node_count + 1) = far_total + 1
    tree%near_start(tree%node_count + 1) = near_total + 1
    call ensure_list(tree%far_list, far_total)
    call ensure_list(tree%near_list, near_total)
    if (status /= SPH_OK) return
    tree%fill(1:tree%node_count) = tree%far_start(1:tree%node_count)
    call fill_far(prefix, 1, prefix%far_count)
    do task = 1, ntasks
      t = tree%task_thread(task)
      call fill_far(buffers(t), tree%task_far(1, task), tree%task_far(2, task))
    end do
    tree%fill(1:tree%node_count) = tree%near_start(1:tree%node_count)
    call fill_near(prefix, 1, prefix%near_count)
    do task = 1, ntasks
      t = tree%task_thread(task)
      call fill_near(buffers(t), tree%task_near(1, task), tree%task_near(2, task))
    end do
    call move_alloc(buffers, tree%buffers)
    missing = 0
    do t = lbound(tree%buffers, 1), ubound(tree%buffers, 1)
      missing = max(missing, tree%buffers(t)%missing)
    end do
    if (missing /= 0) call missing_node(tree, missing, status, message)

  contains

    !> One step of the walk on a task (a, b): its child tasks go to `next`,
    !> a resolved pair to `prefix`; a task that would split a node at or
    !> below the threshold goes to `next` unchanged.
    subroutine expand(a, b)
      integer, intent(in) :: a, b
      integer :: i, j, split, other
      ! No wanted field sums a pair of two nodes without wanted particles (the
      ! other tasks expand as they would without them).
      if (.not. (tree%relevant(a) .or. tree%relevant(b))) return
      if (a == b) then
        if (tree%child_count(a) == 0) then
          call add_near(prefix, a, a, .true.)
        else if (tree%count(a) <= threshold) then
          call keep(a, b)
        else if (.not. tree%held(a)) then
          prefix%missing = a
        else
          expanded = .true.
          do i = tree%child_first(a), tree%child_first(a) + tree%child_count(a) - 1
            do j = i, tree%child_first(a) + tree%child_count(a) - 1
              nnext = nnext + 1
              next(:, nnext) = [i, j]
            end do
          end do
        end if
        return
      end if
      if (accept(tree, theta, a, b)) then
        call add_far(prefix, a, b)
      else if (tree%child_count(a) == 0 .and. tree%child_count(b) == 0) then
        call add_near(prefix, a, b, needs_softening(tree, a, b))
      else
        call choose_split(tree, a, b, split, other)
        if (tree%count(split) <= threshold) then
          call keep(a, b)
        else if (.not. tree%held(split)) then
          prefix%missing = split
        else
          expanded = .true.
          do i = tree%child_first(split), tree%child_first(split) + tree%child_count(split) - 1
            nnext = nnext + 1
            next(:, nnext) = [i, other]
          end do
        end if
      end if
    end subroutine expand

    subroutine keep(a, b)
      integer, intent(in) :: a, b
      nnext = nnext + 1
      next(:, nnext) = [a, b]
    end subroutine keep

    subroutine count_pairs(buffer, far_first, far_last, near_first, near_last)
      type(pair_buffer_t), intent(in) :: buffer
      integer, intent(in) :: far_first, far_last, near_first, near_last
      integer :: p
      do p = far_first, far_last
        tree%far_start(buffer%far(1, p)) = tree%far_start(buffer%far(1, p)) + 1
        tree%far_start(buffer%far(2, p)) = tree%far_start(buffer%far(2, p)) + 1
      end do
      do p = near_first, near_last
        tree%near_start(buffer%near(1, p)) = tree%near_start(buffer%near(1, p)) + 1
        if (buffer%near(1, p) /= abs(buffer%near(2, p))) &
          tree%near_start(abs(buffer%near(2, p))) = tree%near_start(abs(buffer%near(2, p))) + 1
      end do
    end subroutine count_pairs

    subroutine fill_far(buffer, far_first, far_last)
      type(pair_buffer_t), intent(in) :: buffer
      integer, intent(in) :: far_first, far_last
      integer :: p, i, j
      do p = far_first, far_last
        i = buffer%far(1, p)
        j = buffer%far(2, p)
        tree%far_list(tree%fill(i)) = j
        tree%fill(i) = tree%fill(i) + 1
        tree%far_list(tree%fill(j)) = i
        tree%fill(j) = tree%fill(j) + 1
      end do
    end subroutine fill_far

    !> Near entries carry the sign of their pair: negative for softened pairs.
    subroutine fill_near(buffer, near_first, near_last)
      type(pair_buffer_t), intent(in) :: buffer
      integer, intent(in) :: near_first, near_last
      integer :: p, i, j, sign_of_pair
      do p = near_first, near_last
        i = buffer%near(1, p)
        j = abs(buffer%near(2, p))
        sign_of_pair = sign(1, buffer%near(2, p))
        tree%near_list(tree%fill(i)) = sign_of_pair*j
        tree%fill(i) = tree%fill(i) + 1
        if (i /= j) then
          tree%near_list(tree%fill(j)) = sign_of_pair*i
          tree%fill(j) = tree%fill(j) + 1
        end if
      end do
    end subroutine fill_near

    subroutine ensure_list(list, length)
      integer, allocatable, intent(inout) :: list(:)
      integer, intent(in) :: length
      if (allocated(list)) then
        if (size(list) >= length) return
        deallocate (list)
      end if
      allocate (list(max(length, 1)), stat=stat)
      if (stat /= 0) call set_error(status, message, SPH_ERR_MEMORY, &
                                    'gravity: cannot allocate the interaction lists')
    end subroutine ensure_list
  end subroutine walk

  !> The walk of one task (a, b) with an explicit stack.
  subroutine walk_task(tree, theta, a0, b0, buffer)
    type(gravity_tree_t), intent(in) :: tree
    real(dp), intent(in) :: theta
    integer, intent(in) :: a0, b0
    type(pair_buffer_t), intent(inout) :: buffer
    integer, allocatable :: stack(:, :)
    integer :: top, a, b, i, j, split, other
    allocate (stack(2, 1024))
    top = 1
    stack(:, 1) = [a0, b0]
    do while (top > 0)
      a = stack(1, top)
      b = stack(2, top)
      top = top - 1
      ! No wanted field sums a pair of two nodes without wanted particles,
      ! nor any pair below it (their descendants hold none either).
      if (.not. (tree%relevant(a) .or. tree%relevant(b))) cycle
      if (a == b) then
        if (tree%child_count(a) == 0) then
          call add_near(buffer, a, a, .true.)
          cycle
        end if
        if (.not. tree%held(a)) then
          buffer%missing = a
          cycle
        end if
        do i = tree%child_first(a), tree%child_first(a) + tree%child_count(a) - 1
          do j = i, tree%child_first(a) + tree%child_count(a) - 1
            call push(i, j)
          end do
        end do
      else if (accept(tree, theta, a, b)) then
        call add_far(buffer, a, b)
      else if (tree%child_count(a) == 0 .and. tree%child_count(b) == 0) then
        call add_near(buffer, a, b, needs_softening(tree, a, b))
      else
        call choose_split(tree, a, b, split, other)
        if (.not. tree%held(split)) then
          buffer%missing = split
          cycle
        end if
        do i = tree%child_first(split), tree%child_first(split) + tree%child_count(split) - 1
          call push(i, other)
        end do
      end if
    end do
  contains
    subroutine push(i, j)
      integer, intent(in) :: i, j
      integer, allocatable :: bigger(:, :)
      if (top == size(stack, 2)) then
        allocate (bigger(2, 2*size(stack, 2)))
        bigger(:, 1:top) = stack(:, 1:top)
        call move_alloc(bigger, stack)
      end if
      top = top + 1
      stack(:, top) = [i, j]
    end subroutine push
  end subroutine walk_task

  !> Multipole acceptance (symmetric in a, b): well separated for the
  !> opening angle, and no pair between the nodes within its softening reach.
  pure logical function accept(tree, theta, a, b)
    type(gravity_tree_t), intent(in) :: tree
    real(dp), intent(in) :: theta
    integer, intent(in) :: a, b
    real(dp) :: d2, extent, gap
    d2 = centre_distance2(tree, a, b)
    extent = tree%radius(a) + tree%radius(b)
    ! d - extent >= reach, squared (both sides are non-negative).
    gap = extent + max(tree%reach(a), tree%reach(b))
    accept = extent*extent < theta*theta*d2 .and. d2 >= gap*gap
  end function accept

  !> Whether a pair of leaves may hold particles within their softening reach.
  pure logical function needs_softening(tree, a, b)
    type(gravity_tree_t), intent(in) :: tree
    integer, intent(in) :: a, b
    real(dp) :: gap
    gap = tree%radius(a) + tree%radius(b) + max(tree%reach(a), tree%reach(b))
    needs_softening = centre_distance2(tree, a, b) < gap*gap
  end function needs_softening

  pure real(dp) function centre_distance2(tree, a, b)
    type(gravity_tree_t), intent(in) :: tree
    integer, intent(in) :: a, b
    real(dp) :: dx, dy, dz
    dx = tree%moments(M_CENTRE, a) - tree%moments(M_CENTRE, b)
    dy = tree%moments(M_CENTRE + 1, a) - tree%moments(M_CENTRE + 1, b)
    dz = tree%moments(M_CENTRE + 2, a) - tree%moments(M_CENTRE + 2, b)
    centre_distance2 = dx*dx + dy*dy + dz*dz
  end function centre_distance2

  !> Split the larger node (a leaf is never split); ties split a.
  pure subroutine choose_split(tree, a, b, split, other)
    type(gravity_tree_t), intent(in) :: tree
    integer, intent(in) :: a, b
    integer, intent(out) :: split, other
    if (tree%child_count(b) == 0 .or. &
        (tree%child_count(a) > 0 .and. tree%radius(a) >= tree%radius(b))) then
      split = a
      other = b
    else
      split = b
      other = a
    end if
  end subroutine choose_split

  subroutine reset_buffer(buffer)
    type(pair_buffer_t), intent(inout) :: buffer
    buffer%far_count = 0
    buffer%near_count = 0
    buffer%missing = 0
    if (.not. allocated(buffer%far)) allocate (buffer%far(2, 4096), buffer%near(2, 4096))
  end subroutine reset_buffer

  subroutine add_far(buffer, a, b)
    type(pair_buffer_t), intent(inout) :: buffer
    integer, intent(in) :: a, b
    integer, allocatable :: bigger(:, :)
    if (buffer%far_count == size(buffer%far, 2)) then
      allocate (bigger(2, 2*size(buffer%far, 2)))
      bigger(:, 1:buffer%far_count) = buffer%far(:, 1:buffer%far_count)
      call move_alloc(bigger, buffer%far)
    end if
    buffer%far_count = buffer%far_count + 1
    buffer%far(1, buffer%far_count) = a
    buffer%far(2, buffer%far_count) = b
  end subroutine add_far

  subroutine add_near(buffer, a, b, softened)
    type(pair_buffer_t), intent(inout) :: buffer
    integer, intent(in) :: a, b
    logical, intent(in) :: softened
    integer, allocatable :: bigger(:, :)
    if (buffer%near_count == size(buffer%near, 2)) then
      allocate (bigger(2, 2*size(buffer%near, 2)))
      bigger(:, 1:buffer%near_count) = buffer%near(:, 1:buffer%near_count)
      call move_alloc(bigger, buffer%near)
    end if
    buffer%near_count = buffer%near_count + 1
    buffer%near(1, buffer%near_count) = a
    buffer%near(2, buffer%near_count) = merge(-b, b, softened)
  end subroutine add_near

  ! ------------------------------------------------------------------ fields

  !> The local field C of every node from its multipole sources (gather):
  !> the sources' moments gathered in blocks, their terms computed in a loop
  !> the compiler vectorises, then added source by source in list order.
  subroutine multipole_fields(tree)
    type(gravity_tree_t), intent(inout) :: tree
    integer, parameter :: block = 128
    integer :: node, first, last, count, k
    real(dp) :: c(NFIELD), centre(3)
    real(dp), allocatable :: sources(:, :), terms(:, :)
    !$omp parallel default(shared) private(node, first, last, count, k, c, centre, sources, &
    !$omp terms)
    allocate (sources(NMOMENTS, block), terms(block, NFIELD))
    !$omp do schedule(dynamic, 32)
    do node = 1, tree%node_count
      c = 0.0_dp
      if (.not. tree%relevant(node)) then
        tree%field(:, node) = c
        cycle
      end if
      centre = tree%moments(M_CENTRE:M_CENTRE + 2, node)
      do first = tree%far_start(node), tree%far_start(node + 1) - 1, block
        last = min(first + block - 1, tree%far_start(node + 1) - 1)
        count = last - first + 1
        do k = 1, count
          sources(:, k) = tree%moments(:, tree%far_list(first + k - 1))
        end do
        call multipole_terms(count, block, centre, sources, terms)
        call add_columns(count, block, terms, c)
      end do
      tree%field(:, node) = c
    end do
    !$omp end do
    !$omp end parallel
  end subroutine multipole_fields

  !> c(j) += the sum of terms(1:count, j) for each column j, in a fixed
  !> pattern (four running sums over k mod 4, then paired): the same bits for
  !> the same list, and a loop the compiler vectorises.
  pure subroutine add_columns(count, rows, terms, c)
    integer, intent(in) :: count, rows
    real(dp), intent(in) :: terms(rows, NFIELD)
    real(dp), intent(inout) :: c(NFIELD)
    integer :: j
    do j = 1, NFIELD
      c(j) = c(j) + fixed_sum(count, terms(:, j))
    end do
  end subroutine add_columns

  !> The field terms of `count` sources (moments M, z, Q in the rows of
  !> `sources`, one column per source) at `centre`:
  !>   C0 = M D0 + Q:D2/2,  C1 = M D1 + Q:D3/2,  C2 = M D2,  C3 = M D3,
  !> D_n the derivatives of 1/|R| at R = centre - z (potential -G C0), with
  !> Q:D2 = d2 R.Q.R + d1 tr Q and (Q:D3)_i = d3 (R.Q.R) R_i + d2 (tr Q R_i + 2 (Q.R)_i).
  !> Symmetric tensors: C2 = (xx, xy, xz, yy, yz, zz), C3 = (xxx, xxy, xxz,
  !> xyy, xyz, xzz, yyy, yyz, yzz, zzz).
  pure subroutine multipole_terms(count, rows, centre, sources, terms)
    integer, intent(in) :: count, rows
    real(dp), intent(in) :: centre(3), sources(NMOMENTS, rows)
    real(dp), intent(out) :: terms(rows, NFIELD)
    real(dp) :: x, y, z, r2, inv_r, inv_r2, d0, d1, d2, d3, m, m2, m3
    real(dp) :: qrx, qry, qrz, qrr, trace_q, radial
    integer :: k
    do k = 1, count
      m = sources(M_MASS, k)
      x = centre(1) - sources(M_CENTRE, k)
      y = centre(2) - sources(M_CENTRE + 1, k)
      z = centre(3) - sources(M_CENTRE + 2, k)
      r2 = x*x + y*y + z*z
      inv_r2 = 1.0_dp/r2
      inv_r = sqrt(inv_r2)
      d0 = inv_r
      d1 = -inv_r*inv_r2
      d2 = -3.0_dp*d1*inv_r2
      d3 = -5.0_dp*d2*inv_r2
      qrx = sources(M_QUAD, k)*x + sources(M_QUAD + 1, k)*y + sources(M_QUAD + 2, k)*z
      qry = sources(M_QUAD + 1, k)*x + sources(M_QUAD + 3, k)*y + sources(M_QUAD + 4, k)*z
      qrz = sources(M_QUAD + 2, k)*x + sources(M_QUAD + 4, k)*y + sources(M_QUAD + 5, k)*z
      qrr = qrx*x + qry*y + qrz*z
      trace_q = sources(M_QUAD, k) + sources(M_QUAD + 3, k) + sources(M_QUAD + 5, k)
      terms(k, 1) = m*d0 + 0.5_dp*(d2*qrr + d1*trace_q)
      radial = m*d1 + 0.5_dp*(d3*qrr + d2*trace_q)
      terms(k, 2) = radial*x + d2*qrx
      terms(k, 3) = radial*y + d2*qry
      terms(k, 4) = radial*z + d2*qrz
      m2 = m*d2
      terms(k, 5) = m2*x*x + m*d1
      terms(k, 6) = m2*x*y
      terms(k, 7) = m2*x*z
      terms(k, 8) = m2*y*y + m*d1
      terms(k, 9) = m2*y*z
      terms(k, 10) = m2*z*z + m*d1
      m3 = m*d3
      terms(k, 11) = m3*x*x*x + 3.0_dp*m2*x
      terms(k, 12) = m3*x*x*y + m2*y
      terms(k, 13) = m3*x*x*z + m2*z
      terms(k, 14) = m3*x*y*y + m2*x
      terms(k, 15) = m3*x*y*z
      terms(k, 16) = m3*x*z*z + m2*x
      terms(k, 17) = m3*y*y*y + 3.0_dp*m2*y
      terms(k, 18) = m3*y*y*z + m2*z
      terms(k, 19) = m3*y*z*z + m2*y
      terms(k, 20) = m3*z*z*z + 3.0_dp*m2*z
    end do
  end subroutine multipole_terms

  !> Shift each node's field to its children, top down (exact for the cubic).
  subroutine pass_fields_down(tree)
    type(gravity_tree_t), intent(inout) :: tree
    integer :: level, node, p
    real(dp) :: s(3)
    do level = 1, tree%level_count - 1
      !$omp parallel do schedule(static) private(p, s)
      do node = tree%level_start(level), tree%level_start(level + 1) - 1
        if (.not. tree%relevant(node)) cycle
        p = tree%parent(node)
        s = tree%moments(M_CENTRE:M_CENTRE + 2, node) - tree%moments(M_CENTRE:M_CENTRE + 2, p)
        tree%field(:, node) = tree%field(:, node) + shifted_field(tree%field(:, p), s)
      end do
      !$omp end parallel do
    end do
  end subroutine pass_fields_down

  !> The Taylor coefficients about z + s of the cubic with coefficients c about z.
  pure function shifted_field(c, s) result(shifted)
    real(dp), intent(in) :: c(NFIELD), s(3)
    real(dp) :: shifted(NFIELD)
    real(dp) :: c3s(6), c3ss(3), c2s(3)
    ! C3 . s (symmetric 3x3) and C3 : ss (vector)
    c3s = [c(11)*s(1) + c(12)*s(2) + c(13)*s(3), c(12)*s(1) + c(14)*s(2) + c(15)*s(3), &
           c(13)*s(1) + c(15)*s(2) + c(16)*s(3), c(14)*s(1) + c(17)*s(2) + c(18)*s(3), &
           c(15)*s(1) + c(18)*s(2) + c(19)*s(3), c(16)*s(1) + c(19)*s(2) + c(20)*s(3)]
    c3ss = symmetric_times(c3s, s)
    c2s = symmetric_times(c(5:10), s)
    shifted(1) = c(1) + dot_product(c(2:4), s) + 0.5_dp*dot_product(c2s, s) &
                 + dot_product(c3ss, s)/6.0_dp
    shifted(2:4) = c(2:4) + c2s + 0.5_dp*c3ss
    shifted(5:10) = c(5:10) + c3s
    shifted(11:20) = c(11:20)
  end function shifted_field

  !> A symmetric 3x3 tensor (xx, xy, xz, yy, yz, zz) times a vector.
  pure function symmetric_times(t, s) result(ts)
    real(dp), intent(in) :: t(6), s(3)
    real(dp) :: ts(3)
    ts = [t(1)*s(1) + t(2)*s(2) + t(3)*s(3), t(2)*s(1) + t(4)*s(2) + t(5)*s(3), &
          t(3)*s(1) + t(5)*s(2) + t(6)*s(3)]
  end function symmetric_times

  !> Acceleration and potential of every particle: its leaf's field at its
  !> position plus the direct sums over the leaf's near list.  The sources of
  !> a leaf are gathered once into contiguous arrays, those of leaves beyond
  !> every softening reach apart from the others; each target then computes
  !> its terms over all of them in loops the compiler vectorises and adds
  !> them in that (fixed) order.
  subroutine leaf_fields(tree, settings, acc, potential)
    type(gravity_tree_t), intent(in) :: tree
    type(gravity_settings_t), intent(in) :: settings
    real(dp), intent(out) :: acc(:, :), potential(:)
    type(source_list_t) :: far_sources, near_sources
    integer :: node, i, k, j
    real(dp) :: s(3), c(NFIELD), c2s(3), c3s(6), c3ss(3), sigma, support, g(3), phi
    real(dp) :: self_potential, self_force
    logical :: zeta_terms
    sigma = kernel_normalisation(settings%kernel, 3)
    support = kernel_support(settings%kernel)
    call softened_shapes(settings%kernel, 0.0_dp, self_potential, self_force)
    ! The correction terms, for every pair when any particle of the whole set
    ! has them (so that each pair's force stays antisymmetric).
    zeta_terms = tree%zeta_terms
    !$omp parallel do schedule(static)
    do k = 1, tree%n
      if (.not. tree%pwanted(k)) then
        acc(:, tree%order(k)) = 0.0_dp
        potential(tree%order(k)) = 0.0_dp
      end if
    end do
    !$omp end parallel do
    !$omp parallel default(shared) &
    !$omp private(i, k, j, s, c, c2s, c3s, c3ss, g, phi, far_sources, near_sources)
    !$omp do schedule(dynamic, 16)
    do node = 1, tree%node_count
      if (tree%child_count(node) /= 0 .or. .not. tree%relevant(node)) cycle
      call gather_sources(node, far_sources, near_sources)
      c = tree%field(:, node)
      do i = 1, tree%count(node)
        k = tree%first(node) + i - 1
        if (.not. tree%pwanted(k)) cycle
        ! The far field: acc = G [C1 + C2.s + C3:ss/2], Phi = -G [C0 + ...].
        s = [tree%px(k), tree%py(k), tree%pz(k)] - tree%moments(M_CENTRE:M_CENTRE + 2, node)
        c2s = symmetric_times(c(5:10), s)
        c3s = [c(11)*s(1) + c(12)*s(2) + c(13)*s(3), c(12)*s(1) + c(14)*s(2) + c(15)*s(3), &
               c(13)*s(1) + c(15)*s(2) + c(16)*s(3), c(14)*s(1) + c(17)*s(2) + c(18)*s(3), &
               c(15)*s(1) + c(18)*s(2) + c(19)*s(3), c(16)*s(1) + c(19)*s(2) + c(20)*s(3)]
        c3ss = symmetric_times(c3s, s)
        g = c(2:4) + c2s + 0.5_dp*c3ss
        ! With the self term of the softened potential (b = a).
        phi = -(c(1) + dot_product(c(2:4), s) + 0.5_dp*dot_product(c2s, s) &
                + dot_product(c3ss, s)/6.0_dp) + tree%pmass(k)*self_potential/tree%psoft(k)
        call newtonian_terms(far_sources, tree%px(k), tree%py(k), tree%pz(k))
        call sum_terms(far_sources%count, far_sources%tx, far_sources%ty, far_sources%tz, &
                       far_sources%tp, g, phi)
        call newtonian_terms(near_sources, tree%px(k), tree%py(k), tree%pz(k))
        call soften_terms(near_sources, k, sigma, support, settings%kernel, zeta_terms)
        call sum_terms(near_sources%count, near_sources%tx, near_sources%ty, near_sources%tz, &
                       near_sources%tp, g, phi)
        j = tree%order(k)
        acc(1:3, j) = settings%constant*g
        potential(j) = settings%constant*phi
      end do
    end do
    !$omp end do
    !$omp end parallel

  contains

    !> The particles of the leaves on the near row of `node`: those of leaves
    !> beyond every softening reach into `far_sources`, the others into
    !> `near_sources`, each in row order.
    subroutine gather_sources(node, far_sources, near_sources)
      integer, intent(in) :: node
      type(source_list_t), intent(inout) :: far_sources, near_sources
      integer :: j, source
      far_sources%count = 0
      near_sources%count = 0
      do j = tree%near_start(node), tree%near_start(node + 1) - 1
        source = tree%near_list(j)
        if (source > 0) then
          call append_leaf(far_sources, source, .false.)
        else
          call append_leaf(near_sources, -source, .true.)
        end if
      end do
    end subroutine gather_sources

    !> Append a leaf's particles: positions and masses, and for sources that
    !> may be softened (`softening`) also their reach, h, zeta and slot.
    subroutine append_leaf(list, leaf, softening)
      type(source_list_t), intent(inout) :: list
      integer, intent(in) :: leaf
      logical, intent(in) :: softening
      integer :: first, count, m
      first = tree%first(leaf)
      count = tree%count(leaf)
      call reserve_sources(list, list%count + count)
      m = list%count
      list%x(m + 1:m + count) = tree%px(first:first + count - 1)
      list%y(m + 1:m + count) = tree%py(first:first + count - 1)
      list%z(m + 1:m + count) = tree%pz(first:first + count - 1)
      list%mass(m + 1:m + count) = tree%pmass(first:first + count - 1)
      if (softening) then
        list%reach2(m + 1:m + count) = tree%preach(first:first + count - 1)**2
        list%soft(m + 1:m + count) = tree%psoft(first:first + count - 1)
        list%zeta(m + 1:m + count) = tree%pzeta(first:first + count - 1)
        do m = 0, count - 1
          list%slot(list%count + m + 1) = first + m
        end do
      end if
      list%count = list%count + count
    end subroutine append_leaf

    !> Newtonian terms -m_b (r_a - r_b) / r^3 and -m_b / r of every source
    !> at the target (xa, ya, za); r = 0 (the target itself) gives finite
    !> garbage that soften_terms replaces.
    subroutine newtonian_terms(list, xa, ya, za)
      type(source_list_t), intent(inout) :: list
      real(dp), intent(in) :: xa, ya, za
      call point_terms(list%count, list%x, list%y, list%z, list%mass, xa, ya, za, list%tx, &
                       list%ty, list%tz, list%tp, list%r2)
    end subroutine newtonian_terms

    !> The softened terms (Price & Monaghan 2007) in place of the Newtonian
    !> ones for the sources within reach of target slot k, and none for k
    !> itself: the pairs within reach are flagged and listed without
    !> branches, gathered, computed in vectorised loops and put in place.
    subroutine soften_terms(list, k, sigma, support, kernel, zeta_terms)
      type(source_list_t), intent(inout) :: list
      integer, intent(in) :: k, kernel
      real(dp), intent(in) :: sigma, support
      logical, intent(in) :: zeta_terms
      integer :: close_count
      call close_sources(list%count, list%r2, list%reach2, tree%preach(k)**2, list%flag, &
                         list%close, close_count)
      if (close_count == 0) return
      call gather_close(close_count, list%close, list%slot, k, list%r2, list%x, list%y, &
                        list%z, list%mass, list%soft, list%zeta, tree%psoft(k), list%r, &
                        list%qa, list%qb, list%cx, list%cy, list%cz, list%cmass, list%csoft, &
                        list%czeta)
      call softened_shapes_many(kernel, close_count, list%qa, list%phi_a, list%f_a)
      call softened_shapes_many(kernel, close_count, list%qb, list%phi_b, list%f_b)
      if (zeta_terms) then
        call kernel_shape_many(kernel, 3, close_count, list%qa, list%w, list%dw_a)
        call kernel_shape_many(kernel, 3, close_count, list%qb, list%w, list%dw_b)
      else
        list%dw_a(1:close_count) = 0.0_dp
        list%dw_b(1:close_count) = 0.0_dp
      end if
      call close_terms(close_count, tree%px(k), tree%py(k), tree%pz(k), tree%psoft(k), &
                       tree%pzeta(k), sigma, list%r, list%cx, list%cy, list%cz, list%cmass, &
                       list%csoft, list%czeta, list%phi_a, list%f_a, list%phi_b, list%f_b, &
                       list%dw_a, list%dw_b, list%ctx, list%cty, list%ctz, list%ctp)
      call scatter_close(close_count, list%close, list%ctx, list%cty, list%ctz, list%ctp, &
                         list%tx, list%ty, list%tz, list%tp)
    end subroutine soften_terms
  end subroutine leaf_fields

  !> close(1:close_count): the sources with r^2 < max(R h_a, R h_b)^2 (the
  !> flags in a vectorised loop, the list without branches).
  pure subroutine close_sources(count, r2, reach2, reach_a2, flag, close, close_count)
    integer, intent(in) :: count
    real(dp), intent(in) :: r2(count), reach2(count), reach_a2
    integer, intent(out) :: flag(count), close(count + 1), close_count
    integer :: j
    do j = 1, count
      flag(j) = merge(1, 0, r2(j) < max(reach_a2, reach2(j)))
    end do
    close_count = 0
    do j = 1, count
      close(close_count + 1) = j
      close_count = close_count + flag(j)
    end do
  end subroutine close_sources

  !> The close sources' data in contiguous arrays, r and q at both softening
  !> lengths; the target itself (slot k) gets zero mass, so it adds nothing.
  pure subroutine gather_close(close_count, close, slot, k, r2, x, y, z, mass, soft, zeta, &
                               soft_a, r, qa, qb, cx, cy, cz, cmass, csoft, czeta)
    integer, intent(in) :: close_count, close(close_count), slot(*), k
    real(dp), intent(in) :: r2(*), x(*), y(*), z(*), mass(*), soft(*), zeta(*), soft_a
    real(dp), intent(out) :: r(close_count), qa(close_count), qb(close_count)
    real(dp), intent(out) :: cx(close_count), cy(close_count), cz(close_count)
    real(dp), intent(out) :: cmass(close_count), csoft(close_count), czeta(close_count)
    real(dp) :: inv_ha
    integer :: m, j
    inv_ha = 1.0_dp/soft_a
    do m = 1, close_count
      j = close(m)
      r(m) = sqrt(r2(j))
      cx(m) = x(j)
      cy(m) = y(j)
      cz(m) = z(j)
      cmass(m) = merge(0.0_dp, mass(j), slot(j) == k)
      csoft(m) = soft(j)
      czeta(m) = zeta(j)
      qa(m) = r(m)*inv_ha
      qb(m) = r(m)/soft(j)
    end do
  end subroutine gather_close

  !> The softened pair terms (Price & Monaghan 2007) of the close sources:
  !>   radial = (phi'(r, h_a) + phi'(r, h_b)) / 2
  !>          + (zeta_a/Omega_a dW/dr(r, h_a) + zeta_b/Omega_b dW/dr(r, h_b)) / 2,
  !>   t = -m_b radial (r_a - r_b) / r,  t_phi = m_b (phi(r, h_a) + phi(r, h_b)) / 2,
  !> with dw = dW/dq (zero beyond the support; zero arrays without zeta terms)
  !> and no force between coincident particles (r = 0).
  pure subroutine close_terms(close_count, xa, ya, za, soft_a, zeta_a, sigma, r, cx, cy, cz, &
                              cmass, csoft, czeta, phi_a, f_a, phi_b, f_b, dw_a, dw_b, ctx, &
                              cty, ctz, ctp)
    integer, intent(in) :: close_count
    real(dp), intent(in) :: xa, ya, za, soft_a, zeta_a, sigma
    real(dp), intent(in), dimension(close_count) :: r, cx, cy, cz, cmass, csoft, czeta, &
                                                     phi_a, f_a, phi_b, f_b, dw_a, dw_b
    real(dp), intent(out), dimension(close_count) :: ctx, cty, ctz, ctp
    real(dp) :: inv_ha, inv_hb, grad_a, radial, factor
    integer :: m
    inv_ha = 1.0_dp/soft_a
    grad_a = 0.5_dp*zeta_a*sigma*(inv_ha*inv_ha)*(inv_ha*inv_ha)
    do m = 1, close_count
      inv_hb = 1.0_dp/csoft(m)
      radial = 0.5_dp*(f_a(m)*inv_ha*inv_ha + f_b(m)*inv_hb*inv_hb) + grad_a*dw_a(m) &
               + 0.5_dp*czeta(m)*sigma*(inv_hb*inv_hb)*(inv_hb*inv_hb)*dw_b(m)
      factor = merge(-cmass(m)*radial/max(r(m), tiny(1.0_dp)), 0.0_dp, r(m) > 0.0_dp)
      ctx(m) = factor*(xa - cx(m))
      cty(m) = factor*(ya - cy(m))
      ctz(m) = factor*(za - cz(m))
      ctp(m) = cmass(m)*0.5_dp*(phi_a(m)*inv_ha + phi_b(m)*inv_hb)
    end do
  end subroutine close_terms

  !> Put the close terms in place of the Newtonian ones.
  pure subroutine scatter_close(close_count, close, ctx, cty, ctz, ctp, tx, ty, tz, tp)
    integer, intent(in) :: close_count, close(close_count)
    real(dp), intent(in), dimension(close_count) :: ctx, cty, ctz, ctp
    real(dp), intent(inout) :: tx(*), ty(*), tz(*), tp(*)
    integer :: m
    do m = 1, close_count
      tx(close(m)) = ctx(m)
      ty(close(m)) = cty(m)
      tz(close(m)) = ctz(m)
      tp(close(m)) = ctp(m)
    end do
  end subroutine scatter_close

  !> g += the sums of the terms, phi += that of the potential terms (each in
  !> the fixed pattern of fixed_sum).
  pure subroutine sum_terms(count, tx, ty, tz, tp, g, phi)
    integer, intent(in) :: count
    real(dp), intent(in) :: tx(count), ty(count), tz(count), tp(count)
    real(dp), intent(inout) :: g(3), phi
    g(1) = g(1) + fixed_sum(count, tx)
    g(2) = g(2) + fixed_sum(count, ty)
    g(3) = g(3) + fixed_sum(count, tz)
    phi = phi + fixed_sum(count, tp)
  end subroutine sum_terms

  !> The sum of values(1:count) in a fixed pattern: four running sums over
  !> k mod 4, added in pairs, then the remainder.  It depends on the order of
  !> the values alone (the same bits for any thread count), and the
  !> compiler vectorises it (the four sums are the lanes of one register).
  pure real(dp) function fixed_sum(count, values) result(total)
    integer, intent(in) :: count
    real(dp), intent(in) :: values(*)
    real(dp) :: s1, s2, s3, s4
    integer :: k, whole
    s1 = 0.0_dp
    s2 = 0.0_dp
    s3 = 0.0_dp
    s4 = 0.0_dp
    whole = count - mod(count, 4)
    do k = 1, whole, 4
      s1 = s1 + values(k)
      s2 = s2 + values(k + 1)
      s3 = s3 + values(k + 2)
      s4 = s4 + values(k + 3)
    end do
    total = (s1 + s2) + (s3 + s4)
    do k = whole + 1, count
      total = total + values(k)
    end do
  end function fixed_sum

  !> The Newtonian terms of `count` point sources at (xa, ya, za), one
  !> array per output (explicit shapes: no alias checks, so it vectorises).
  pure subroutine point_terms(count, x, y, z, mass, xa, ya, za, tx, ty, tz, tp, r2)
    integer, intent(in) :: count
    real(dp), intent(in) :: x(count), y(count), z(count), mass(count), xa, ya, za
    real(dp), intent(out) :: tx(count), ty(count), tz(count), tp(count), r2(count)
    real(dp) :: dx, dy, dz, inv_r, m_inv_r3
    integer :: j
    do j = 1, count
      dx = xa - x(j)
      dy = ya - y(j)
      dz = za - z(j)
      r2(j) = dx*dx + dy*dy + dz*dz
      inv_r = 1.0_dp/sqrt(max(r2(j), tiny(1.0_dp)))
      m_inv_r3 = mass(j)*(inv_r*inv_r*inv_r)
      tx(j) = -m_inv_r3*dx
      ty(j) = -m_inv_r3*dy
      tz(j) = -m_inv_r3*dz
      tp(j) = -mass(j)*inv_r
    end do
  end subroutine point_terms

  !> Room for `length` sources (the lists only grow).
  subroutine reserve_sources(list, length)
    type(source_list_t), intent(inout) :: list
    integer, intent(in) :: length
    integer :: capacity
    if (allocated(list%x)) then
      if (size(list%x) >= length) return
    end if
    capacity = max(2*length, 1024)
    call grow(list%x)
    call grow(list%y)
    call grow(list%z)
    call grow(list%mass)
    call grow(list%tx)
    call grow(list%ty)
    call grow(list%tz)
    call grow(list%tp)
    call grow(list%r2)
    call grow(list%r)
    call grow(list%qa)
    call grow(list%qb)
    call grow(list%phi_a)
    call grow(list%phi_b)
    call grow(list%f_a)
    call grow(list%f_b)
    call grow(list%w)
    call grow(list%dw_a)
    call grow(list%dw_b)
    call grow(list%reach2)
    call grow(list%soft)
    call grow(list%zeta)
    call grow(list%cx)
    call grow(list%cy)
    call grow(list%cz)
    call grow(list%cmass)
    call grow(list%csoft)
    call grow(list%czeta)
    call grow(list%ctx)
    call grow(list%cty)
    call grow(list%ctz)
    call grow(list%ctp)
    if (allocated(list%close)) deallocate (list%close, list%flag)
    allocate (list%close(capacity + 1), list%flag(capacity))
    block
      integer, allocatable :: copy(:)
      allocate (copy(capacity))
      if (allocated(list%slot)) copy(1:list%count) = list%slot(1:list%count)
      call move_alloc(copy, list%slot)
    end block
  contains
    subroutine grow(array)
      real(dp), allocatable, intent(inout) :: array(:)
      real(dp), allocatable :: copy(:)
      allocate (copy(capacity))
      if (allocated(array)) copy(1:list%count) = array(1:list%count)
      call move_alloc(copy, array)
    end subroutine grow
  end subroutine reserve_sources

  !> Particle pairs summed directly (each once), from the near rows.
  integer(i8) function direct_pairs(tree) result(pairs)
    type(gravity_tree_t), intent(in) :: tree
    integer :: node, j, source
    integer(i8) :: total
    total = 0
    !$omp parallel do schedule(static) private(j, source) reduction(+:total)
    do node = 1, tree%node_count
      if (tree%child_count(node) /= 0) cycle
      do j = tree%near_start(node), tree%near_start(node + 1) - 1
        source = abs(tree%near_list(j))
        if (source == node) then
          total = total + int(tree%count(node), i8)*(tree%count(node) - 1)
        else
          total = total + int(tree%count(node), i8)*tree%count(source)
        end if
      end do
    end do
    !$omp end parallel do
    pairs = total/2
  end function direct_pairs
end module sph_gravity_tree
