!> Neighbour search on a linked cell grid.
!>
!> Particles are binned by a counting sort into cells (O(N)); a query
!> visits only the cells that overlap a sphere of the given radius, so the
!> work per particle is bounded for bounded neighbour numbers.  Axes may be
!> open, periodic (minimum-image convention) or closed by mirror walls; for
!> a query near a mirror wall the search is repeated around the mirrored
!> query point, which yields the reflected images ("mirror ghosts") of the
!> real particles without ever storing ghost particles.
!>
!> The order in which neighbours are returned depends only on the particle
!> positions and indices, never on the thread that asks, so every sum over
!> neighbours is reproducible bit for bit for any number of threads.
module sph_neighbours
  use, intrinsic :: iso_c_binding, only: c_int, c_long, c_double
  use sph_kinds, only: dp
  use sph_errors, only: SPH_OK, SPH_ERR_GEOMETRY, SPH_ERR_MEMORY, set_error
  use sph_config, only: sph_options_t, BOUNDARY_PERIODIC, BOUNDARY_MIRROR
  implicit none
  private

  !> Room for at least a given number of elements in a work array.
  interface ensure_size
    module procedure ensure_size_integer, ensure_size_real
  end interface ensure_size

  !> Particles binned into a regular grid of cells.
  type, public :: cell_grid_t
    integer :: ndim = 3
    integer :: ncell(3) = 1
    real(dp) :: origin(3) = 0.0_dp
    real(dp) :: cell_size(3) = 1.0_dp
    real(dp) :: inverse_cell_size(3) = 1.0_dp
    logical :: periodic(3) = .false.
    logical :: mirror(3) = .false.
    real(dp) :: lower(3) = 0.0_dp       !< box or wall positions (periodic / mirror axes)
    real(dp) :: upper(3) = 1.0_dp
    real(dp) :: box_length(3) = 1.0_dp
    integer, allocatable :: cell_start(:)  !< members of cell c: cell_start(c) .. cell_start(c+1)-1
    integer, allocatable :: members(:)     !< particle indices by cell, by position within a cell
    integer, allocatable :: cell_of(:)     !< cell of each particle (work array of the sort)
    !> The order in which the particle loops visit the particles: cell by
    !> cell, the cells in tiles of visit_tile^D, so that consecutive queries
    !> share their neighbourhood in cache also when N is large.  No result
    !> depends on it (each particle sums its own neighbours in list order).
    integer, allocatable :: visit(:)
    real(dp), allocatable :: cell_h_max(:) !< largest h in each cell (when h was given)
    !> Largest h of the cells whose particles can reach into each cell (their
    !> support R h_max overlaps it): a pair search from that cell needs
    !> radius R max(h_a, cell_reach_h) and no more.
    real(dp), allocatable :: cell_reach_h(:)
    !> Work arrays of dilate_reach: a group index per cell and two fields
    !> over the cells (a filter pass reads the first and writes the second).
    integer, allocatable :: reach_group(:)
    real(dp), allocatable :: dilation_field(:), dilation_scratch(:)
    !> Positions in cell order, one column per axis (x_sorted(k, axis)), so
    !> that a query reads contiguous memory (members(k) is the particle of slot k).
    real(dp), allocatable :: x_sorted(:, :)
    !> (support h)^2 in cell order (grids built with h and support): a pair
    !> search keeps b when r^2 < max((support h_a)^2, reach_squared(slot of b)).
    real(dp), allocatable :: reach_squared(:)
    real(dp) :: h_max = 0.0_dp             !< largest h of all particles
  end type cell_grid_t

  !> The extent of the whole particle set, for a grid built over part of it
  !> (one rank's particles and their halo): with the bounds of the open axes
  !> and the total count of the whole set, the cells are those that the
  !> whole set would have, so every neighbour list, and with it every sum,
  !> comes out in the same order as in one process.
  type, public :: grid_frame_t
    logical :: given = .false.
    real(dp) :: lower(3) = 0.0_dp   !< smallest coordinate of the whole set (open axes)
    real(dp) :: upper(3) = 0.0_dp   !< largest coordinate of the whole set (open axes)
    integer :: count = 0            !< particles in the whole set
    real(dp) :: h_min = 0.0_dp      !< smallest and largest h of the whole set
    real(dp) :: h_max = 0.0_dp
  end type grid_frame_t

  !> Neighbours found by one query: index, mirror flags, r_a - r_b and |r_a - r_b|.
  type, public :: neighbour_list_t
    integer :: count = 0
    integer, allocatable :: index(:)
    !> bit (axis-1) set when the neighbour is the mirror image across a wall
    !> normal to that axis (its velocity component along the axis flips)
    integer, allocatable :: flip(:)
    !> slot of each neighbour in the cell order of the grid (members(slot) = index)
    integer, allocatable :: slot(:)
    real(dp), allocatable :: dx(:, :)      !< dx(k, axis): one column per axis
    real(dp), allocatable :: r(:)
    !> Scratch of the same length for the loops over the list: q = r / h
    !> and the kernel shape f(q), df/dq at the query's h (`_b`: at h_b), 1/h_b.
    real(dp), allocatable :: q(:), f(:), dfdq(:), f_b(:), dfdq_b(:), inv_h_b(:)
    !> Scratch for per-pair terms, one column per term (pair_terms(k, term)).
    real(dp), allocatable :: pair_terms(:, :)
  end type neighbour_list_t

  !> Columns of neighbour_list_t%pair_terms.
  integer, parameter :: PAIR_TERMS = 10

  interface
    !> neighbour_scan.c: the slots first..last of x_sorted within reach of
    !> `query`, appended as complete list entries; returns how many.
    function sph_scan_run(first, last, x, stride, reach_squared, pair_mode, query, &
                          minimum_image, box_length, two_over_length, radius2, own_reach2, &
                          members, self, flip, sign_flip, index_out, slot_out, flip_out, &
                          dx1_out, dx2_out, dx3_out, r_out) result(kept) bind(C, name='sph_scan_run')
      import :: c_int, c_long, c_double
      integer(c_int), value :: first, last, pair_mode, self, flip
      real(c_double), intent(in) :: x(*), reach_squared(*)
      integer(c_long), value :: stride
      real(c_double), intent(in) :: query(3), box_length(3), two_over_length(3), sign_flip(3)
      integer(c_int), intent(in) :: minimum_image(3), members(*)
      real(c_double), value :: radius2, own_reach2
      integer(c_int), intent(inout) :: index_out(*), slot_out(*), flip_out(*)
      real(c_double), intent(inout) :: dx1_out(*), dx2_out(*), dx3_out(*), r_out(*)
      integer(c_int) :: kept
    end function sph_scan_run
  end interface

  public :: build_grid, check_search_radius, find_neighbours, reserve_list
  public :: wrap_periodic

  !> Never use more cells than this many per particle (keeps memory O(N)).
  integer, parameter :: max_cells_per_particle = 4
  !> Cells per axis of a tile of the visit order.
  integer, parameter :: visit_tile = 8

contains

  !> Bin particles into cells of size at least `min_cell_size` on each axis.
  !> With `h`, also record the largest smoothing length per cell, which
  !> lets pair searches (r < R max(h_a, h_b)) skip cells early.
  !> With `frame` (a part of a larger set, see grid_frame_t), the cells are
  !> those of the whole set.
  subroutine build_grid(grid, opt, n, x, min_cell_size, status, message, h, support, frame)
    type(cell_grid_t), intent(inout) :: grid
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: n
    real(dp), intent(in) :: x(:, :)
    real(dp), intent(in) :: min_cell_size
    real(dp), intent(in), optional :: h(:)
    real(dp), intent(in), optional :: support   !< kernel support in units of h, with h
    type(grid_frame_t), intent(in), optional :: frame
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: axis, i, c, ntotal, alloc_stat
    integer :: cell_coord(3)
    real(dp) :: extent(3), cell_target, xmin, xmax
    integer(kind=8) :: ncells_wanted
    integer :: count_total
    logical :: framed

    status = SPH_OK
    message = ''
    grid%ndim = opt%ndim
    grid%periodic = .false.
    grid%mirror = .false.
    grid%ncell = 1
    framed = .false.
    if (present(frame)) framed = frame%given
    count_total = n
    if (framed) count_total = frame%count
    do axis = 1, opt%ndim
      grid%periodic(axis) = opt%boundary(axis) == BOUNDARY_PERIODIC
      grid%mirror(axis) = opt%boundary(axis) == BOUNDARY_MIRROR
      if (grid%periodic(axis) .or. grid%mirror(axis)) then
        grid%lower(axis) = opt%lower(axis)
        grid%upper(axis) = opt%upper(axis)
        grid%origin(axis) = opt%lower(axis)
        extent(axis) = opt%upper(axis) - opt%lower(axis)
      else if (framed) then
        xmin = frame%lower(axis)
        xmax = frame%upper(axis)
        grid%lower(axis) = xmin
        grid%upper(axis) = xmax
        grid%origin(axis) = xmin
        extent(axis) = max(xmax - xmin, tiny(1.0_dp))
      else
        xmin = minval(x(axis, 1:n))
        xmax = maxval(x(axis, 1:n))
        grid%lower(axis) = xmin
        grid%upper(axis) = xmax
        grid%origin(axis) = xmin
        extent(axis) = max(xmax - xmin, tiny(1.0_dp))
      end if
      grid%box_length(axis) = extent(axis)
    end do

    ! Grow the cells until their number is O(N).
    cell_target = max(min_cell_size, tiny(1.0_dp))
    do
      ncells_wanted = 1
      do axis = 1, opt%ndim
        grid%ncell(axis) = max(1, int(min(extent(axis)/cell_target, 1.0e9_dp)))
        ncells_wanted = ncells_wanted*grid%ncell(axis)
      end do
      if (ncells_wanted <= int(max_cells_per_particle, 8)*max(count_total, 1) + 27) exit
      cell_target = cell_target*1.25_dp
    end do
    do axis = 1, 3
      if (axis <= opt%ndim) then
        grid%cell_size(axis) = extent(axis)/grid%ncell(axis)
      else
        grid%cell_size(axis) = 1.0_dp
      end if
      grid%inverse_cell_size(axis) = 1.0_dp/grid%cell_size(axis)
    end do
    ntotal = product(grid%ncell)

    call ensure_size(grid%cell_start, ntotal + 1, alloc_stat)
    if (alloc_stat == 0) call ensure_size(grid%members, n, alloc_stat)
    if (alloc_stat == 0) call ensure_size(grid%cell_of, n, alloc_stat)
    if (alloc_stat /= 0) then
      call set_error(status, message, SPH_ERR_MEMORY, 'cannot allocate the cell grid')
      return
    end if

    ! Counting sort: count, prefix sum, scatter (stable in particle index),
    ! then each cell's members by position (below).  The loops that write one
    ! element per particle or cell run in parallel; the count and the scatter
    ! stay serial.
    !$omp parallel do schedule(static) private(cell_coord)
    do i = 1, n
      call cell_coordinates(grid, x(:, i), cell_coord)
      grid%cell_of(i) = linear_cell(grid, cell_coord)
    end do
    !$omp end parallel do
    grid%cell_start(1:ntotal + 1) = 0
    do i = 1, n
      c = grid%cell_of(i)
      grid%cell_start(c + 1) = grid%cell_start(c + 1) + 1
    end do
    grid%cell_start(1) = 1
    do c = 1, ntotal
      grid%cell_start(c + 1) = grid%cell_start(c + 1) + grid%cell_start(c)
    end do
    do i = 1, n
      c = grid%cell_of(i)
      grid%members(grid%cell_start(c)) = i
      grid%cell_start(c) = grid%cell_start(c) + 1
    end do
    ! The scatter advanced each start to the next cell's start: shift back.
    do c = ntotal, 1, -1
      grid%cell_start(c + 1) = grid%cell_start(c)
    end do
    grid%cell_start(1) = 1

    call ensure_size(grid%visit, n, alloc_stat)
    if (alloc_stat /= 0) then
      call set_error(status, message, SPH_ERR_MEMORY, 'cannot allocate the cell grid')
      return
    end if

    if (allocated(grid%x_sorted)) then
      if (size(grid%x_sorted, 1) < n) deallocate (grid%x_sorted)
    end if
    if (.not. allocated(grid%x_sorted)) allocate (grid%x_sorted(max(n, 1), 3), stat=alloc_stat)
    if (alloc_stat /= 0) then
      call set_error(status, message, SPH_ERR_MEMORY, 'cannot allocate the cell grid')
      return
    end if
    ! Columns of absent axes, and slots beyond n, hold zeros.
    if (opt%ndim < 3) grid%x_sorted(:, opt%ndim + 1:3) = 0.0_dp
    if (size(grid%x_sorted, 1) > n) grid%x_sorted(n + 1:, 1:opt%ndim) = 0.0_dp
    !$omp parallel do schedule(static)
    do i = 1, n
      grid%x_sorted(i, 1:opt%ndim) = x(1:opt%ndim, grid%members(i))
    end do
    !$omp end parallel do
    ! Within a cell, members in the order of their positions, so that every
    ! neighbour list, and with it every sum of the core, comes out in the
    ! same order whatever the particles' order in memory: reordering the
    ! particle arrays (for locality) leaves each particle's result the same
    ! bits.  Only particles at the same position keep their index order.
    !$omp parallel do schedule(static)
    do c = 1, ntotal
      call sort_cell_by_position(grid, opt%ndim, grid%cell_start(c), grid%cell_start(c + 1) - 1)
    end do
    !$omp end parallel do
    call tile_order(grid)

    ! A stale reach map must never serve a later pair search.
    if (.not. (present(h) .and. present(support)) .and. allocated(grid%cell_reach_h)) &
      deallocate (grid%cell_reach_h)
    if (present(h)) then
      call ensure_size(grid%cell_h_max, ntotal, alloc_stat)
      if (alloc_stat /= 0) then
        call set_error(status, message, SPH_ERR_MEMORY, 'cannot allocate the cell grid')
        return
      end if
      !$omp parallel do schedule(static)
      do c = 1, ntotal
        grid%cell_h_max(c) = 0.0_dp
        do i = grid%cell_start(c), grid%cell_start(c + 1) - 1
          grid%cell_h_max(c) = max(grid%cell_h_max(c), h(grid%members(i)))
        end do
      end do
      !$omp end parallel do
      grid%h_max = maxval(h(1:n))
      if (framed) grid%h_max = max(grid%h_max, frame%h_max)
      if (present(support)) then
        call ensure_size(grid%reach_squared, n, alloc_stat)
        if (alloc_stat /= 0) then
          call set_error(status, message, SPH_ERR_MEMORY, 'cannot allocate the cell grid')
          return
        end if
        !$omp parallel do schedule(static)
        do i = 1, n
          grid%reach_squared(i) = (support*h(grid%members(i)))**2
        end do
        !$omp end parallel do
        call dilate_reach(grid, ntotal, support, status, message)
      end if
    end if
  end subroutine build_grid

  !> Insertion sort of the slots first..last (one cell, a few particles) by
  !> position, axis by axis, then by particle index; members and x_sorted
  !> move together.
  subroutine sort_cell_by_position(grid, ndim, first, last)
    type(cell_grid_t), intent(inout) :: grid
    integer, intent(in) :: ndim, first, last
    integer :: k, j, member
    real(dp) :: position(3)
    do k = first + 1, last
      member = grid%members(k)
      position = grid%x_sorted(k, :)
      j = k - 1
      do while (j >= first)
        if (.not. comes_before(position, member, grid%x_sorted(j, :), grid%members(j))) exit
        grid%members(j + 1) = grid%members(j)
        grid%x_sorted(j + 1, :) = grid%x_sorted(j, :)
        j = j - 1
      end do
      grid%members(j + 1) = member
      grid%x_sorted(j + 1, :) = position
    end do

  contains

    pure logical function comes_before(pos_a, index_a, pos_b, index_b)
      real(dp), intent(in) :: pos_a(3), pos_b(3)
      integer, intent(in) :: index_a, index_b
      integer :: axis
      do axis = 1, ndim
        if (pos_a(axis) /= pos_b(axis)) then
          comes_before = pos_a(axis) < pos_b(axis)
          return
        end if
      end do
      comes_before = index_a < index_b
    end function comes_before
  end subroutine sort_cell_by_position

  !> grid%visit: the particles cell by cell, the cells tile by tile.
  subroutine tile_order(grid)
    type(cell_grid_t), intent(inout) :: grid
    integer :: tx, ty, tz, cx, cy, cz, c, k, count
    count = 0
    do tz = 0, grid%ncell(3) - 1, visit_tile
      do ty = 0, grid%ncell(2) - 1, visit_tile
        do tx = 0, grid%ncell(1) - 1, visit_tile
          do cz = tz, min(tz + visit_tile, grid%ncell(3)) - 1
            do cy = ty, min(ty + visit_tile, grid%ncell(2)) - 1
              do cx = tx, min(tx + visit_tile, grid%ncell(1)) - 1
                c = 1 + cx + grid%ncell(1)*(cy + grid%ncell(2)*cz)
                do k = grid%cell_start(c), grid%cell_start(c + 1) - 1
                  count = count + 1
                  grid%visit(count) = grid%members(k)
                end do
              end do
            end do
          end do
        end do
      end do
    end do
  end subroutine tile_order

  !> cell_reach_h: spread each cell's largest h over the cells its support
  !> R h covers (a max-dilation, so independent of the loop order).
  !>
  !> The cells covered from cell c form a box, reach(c) cells either side
  !> along each axis, and reach depends on h of c alone.  Cells with the same
  !> reach form a group.  A group is spread either cell by cell over its
  !> boxes, or, where that costs more, as a max filter over the whole grid:
  !> the maximum over a box is three one-axis maxima in turn.  Both give the
  !> same maxima exactly, and the cheaper is taken per group by an operation
  !> count.  Uniform h makes one group, and its cost drops from (2 reach + 1)^D
  !> to about D (2 reach + 1) per cell.
  subroutine dilate_reach(grid, ntotal, support, status, message)
    type(cell_grid_t), intent(inout) :: grid
    integer, intent(in) :: ntotal
    real(dp), intent(in) :: support
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    !> Groups beyond this many are spread cell by cell (group 0).
    integer, parameter :: max_groups = 16
    integer :: c, g, known, axis, group_count, alloc_stat
    integer :: reach(3), group_reach(3, max_groups), group_cells(0:max_groups)
    integer(kind=8) :: box_cost, filter_cost

    status = SPH_OK
    message = ''
    call ensure_size(grid%cell_reach_h, ntotal, alloc_stat)
    if (alloc_stat == 0) call ensure_size(grid%reach_group, ntotal, alloc_stat)
    if (alloc_stat == 0) call ensure_size(grid%dilation_field, ntotal, alloc_stat)
    if (alloc_stat == 0) call ensure_size(grid%dilation_scratch, ntotal, alloc_stat)
    if (alloc_stat /= 0) then
      call set_error(status, message, SPH_ERR_MEMORY, 'cannot allocate the cell grid')
      return
    end if

    ! Group the occupied cells by their reach (empty cells spread nothing).
    group_count = 0
    group_cells = 0
    do c = 1, ntotal
      grid%reach_group(c) = -1
      if (grid%cell_h_max(c) <= 0.0_dp) cycle
      reach = cell_reach(grid%cell_h_max(c))
      g = 0
      do known = 1, group_count
        if (all(group_reach(:, known) == reach)) then
          g = known
          exit
        end if
      end do
      if (g == 0 .and. group_count < max_groups) then
        group_count = group_count + 1
        group_reach(:, group_count) = reach
        g = group_count
      end if
      grid%reach_group(c) = g
      group_cells(g) = group_cells(g) + 1
    end do

    grid%cell_reach_h(1:ntotal) = grid%cell_h_max(1:ntotal)
    if (group_cells(0) > 0) call spread_cell_by_cell(0)
    do g = 1, group_count
      box_cost = int(group_cells(g), 8)
      filter_cost = 1
      do axis = 1, grid%ndim
        box_cost = box_cost*span(axis, group_reach(axis, g))
        filter_cost = filter_cost + span(axis, group_reach(axis, g))
      end do
      filter_cost = filter_cost*ntotal
      if (box_cost <= filter_cost) then
        call spread_cell_by_cell(g)
      else
        call spread_by_filter(g)
      end if
    end do

  contains

    !> Cells covered either side along each axis by the support of h.
    pure function cell_reach(h_cell) result(r)
      real(dp), intent(in) :: h_cell
      integer :: r(3), ax
      r = 0
      do ax = 1, grid%ndim
        r(ax) = ceiling(support*h_cell*grid%inverse_cell_size(ax))
      end do
    end function cell_reach

    !> Cells a reach r covers along axis ax (the box's width).
    pure integer function span(ax, r)
      integer, intent(in) :: ax, r
      span = min(2*r + 1, grid%ncell(ax))
    end function span

    !> Cell range covered along axis ax from cell coordinate k with reach r,
    !> unwrapped on a periodic axis (the whole axis when it wraps onto itself).
    pure subroutine cover(ax, k, r, lo, hi)
      integer, intent(in) :: ax, k, r
      integer, intent(out) :: lo, hi
      if (grid%periodic(ax) .and. 2*r + 1 >= grid%ncell(ax)) then
        lo = 0
        hi = grid%ncell(ax) - 1
      else if (grid%periodic(ax)) then
        lo = k - r
        hi = k + r
      else
        lo = max(0, k - r)
        hi = min(grid%ncell(ax) - 1, k + r)
      end if
    end subroutine cover

    pure integer function wrap(ax, cell)
      integer, intent(in) :: ax, cell
      wrap = cell
      if (grid%periodic(ax)) wrap = modulo(cell, grid%ncell(ax))
    end function wrap

    !> Each cell of group g raises the cells of its own box.
    subroutine spread_cell_by_cell(g)
      integer, intent(in) :: g
      integer :: cc, ax, ix, iy, iz, coord(3), lo(3), hi(3), r(3)
      real(dp) :: h_cell
      do cc = 1, ntotal
        if (grid%reach_group(cc) /= g) cycle
        h_cell = grid%cell_h_max(cc)
        r = cell_reach(h_cell)
        coord(1) = modulo(cc - 1, grid%ncell(1))
        coord(2) = modulo((cc - 1)/grid%ncell(1), grid%ncell(2))
        coord(3) = (cc - 1)/(grid%ncell(1)*grid%ncell(2))
        lo = 0
        hi = 0
        do ax = 1, grid%ndim
          call cover(ax, coord(ax), r(ax), lo(ax), hi(ax))
        end do
        do iz = lo(3), hi(3)
          do iy = lo(2), hi(2)
            do ix = lo(1), hi(1)
              associate (target => 1 + wrap(1, ix) + grid%ncell(1) &
                                   *(wrap(2, iy) + grid%ncell(2)*wrap(3, iz)))
                grid%cell_reach_h(target) = max(grid%cell_reach_h(target), h_cell)
              end associate
            end do
          end do
        end do
      end do
    end subroutine spread_cell_by_cell

    !> Group g's largest h on its cells (zero elsewhere), max-filtered along
    !> each axis in turn with the group's reach, raises cell_reach_h.
    subroutine spread_by_filter(g)
      integer, intent(in) :: g
      integer :: cc, ax
      !$omp parallel do schedule(static)
      do cc = 1, ntotal
        grid%dilation_field(cc) = 0.0_dp
        if (grid%reach_group(cc) == g) grid%dilation_field(cc) = grid%cell_h_max(cc)
      end do
      !$omp end parallel do
      do ax = 1, grid%ndim
        call filter_axis(ax, group_reach(ax, g))
      end do
      !$omp parallel do schedule(static)
      do cc = 1, ntotal
        grid%cell_reach_h(cc) = max(grid%cell_reach_h(cc), grid%dilation_field(cc))
      end do
      !$omp end parallel do
    end subroutine spread_by_filter

    !> dilation_field(k) becomes the largest of dilation_field over the cells
    !> within reach r of k along axis ax (wrapped on a periodic axis),
    !> through dilation_scratch; the lines along ax are independent.
    subroutine filter_axis(ax, r)
      integer, intent(in) :: ax, r
      integer :: stride, line, first, k, j, lo, hi, length, cc
      real(dp) :: largest
      length = grid%ncell(ax)
      stride = 1
      if (ax >= 2) stride = grid%ncell(1)
      if (ax == 3) stride = grid%ncell(1)*grid%ncell(2)
      !$omp parallel do schedule(static) private(first, k, j, lo, hi, largest)
      do line = 0, ntotal/length - 1
        ! The first cell of this line: lines run over the other two axes.
        first = 1 + modulo(line, stride) + (line/stride)*stride*length
        do k = 0, length - 1
          call cover(ax, k, r, lo, hi)
          largest = 0.0_dp
          do j = lo, hi
            largest = max(largest, grid%dilation_field(first + wrap(ax, j)*stride))
          end do
          grid%dilation_scratch(first + k*stride) = largest
        end do
      end do
      !$omp end parallel do
      !$omp parallel do schedule(static)
      do cc = 1, ntotal
        grid%dilation_field(cc) = grid%dilation_scratch(cc)
      end do
      !$omp end parallel do
    end subroutine filter_axis

  end subroutine dilate_reach

  !> A search radius must fit twice into every periodic or mirrored axis,
  !> otherwise one neighbour would be seen through several images.
  subroutine check_search_radius(grid, radius, status, message)
    type(cell_grid_t), intent(in) :: grid
    real(dp), intent(in) :: radius
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: axis
    character(len=128) :: text
    status = SPH_OK
    message = ''
    do axis = 1, grid%ndim
      if ((grid%periodic(axis) .or. grid%mirror(axis)) &
          .and. 2.0_dp*radius >= grid%box_length(axis)) then
        write (text, '(a,i0,a,es10.3,a,es10.3)') 'axis ', axis, ': box length ', &
          grid%box_length(axis), ' <= twice the search radius ', radius
        call set_error(status, message, SPH_ERR_GEOMETRY, &
                       'box too small for the kernel support ('//trim(text)//')')
        return
      end if
    end do
  end subroutine check_search_radius

  !> Make sure a list can hold at least `capacity` neighbours (the found
  !> ones are kept; the scratch arrays are not).
  subroutine reserve_list(list, capacity)
    type(neighbour_list_t), intent(inout) :: list
    integer, intent(in) :: capacity
    integer, allocatable :: itmp(:)
    real(dp), allocatable :: rtmp(:, :)
    integer :: old
    if (.not. allocated(list%index)) then
      allocate (list%index(capacity), list%flip(capacity), list%slot(capacity), &
                list%dx(capacity, 3))
      call grow(list%r, 0)
      call grow_scratch()
      list%count = 0
      return
    end if
    old = size(list%index)
    if (old >= capacity) return
    allocate (itmp(capacity))
    itmp(1:old) = list%index(1:old)
    call move_alloc(itmp, list%index)
    allocate (itmp(capacity))
    itmp(1:old) = list%flip(1:old)
    call move_alloc(itmp, list%flip)
    allocate (itmp(capacity))
    itmp(1:old) = list%slot(1:old)
    call move_alloc(itmp, list%slot)
    allocate (rtmp(capacity, 3))
    rtmp(1:old, :) = list%dx(1:old, :)
    call move_alloc(rtmp, list%dx)
    call grow(list%r, old)
    call grow_scratch()

  contains

    subroutine grow_scratch()
      if (allocated(list%q)) deallocate (list%q, list%f, list%dfdq, list%f_b, list%dfdq_b, &
                                         list%inv_h_b, list%pair_terms)
      allocate (list%q(capacity), list%f(capacity), list%dfdq(capacity), &
                list%f_b(capacity), list%dfdq_b(capacity), list%inv_h_b(capacity), &
                list%pair_terms(capacity, PAIR_TERMS))
      ! Defined throughout: a column that a pass reads but an option leaves
      ! unfilled (the reconstructed approach speeds without reconstruction).
      list%pair_terms = 0.0_dp
    end subroutine grow_scratch

    !> Reallocate to `capacity`, keeping the first `keep` values.
    subroutine grow(array, keep)
      real(dp), allocatable, intent(inout) :: array(:)
      integer, intent(in) :: keep
      real(dp), allocatable :: tmp(:)
      allocate (tmp(capacity))
      if (keep > 0) tmp(1:keep) = array(1:keep)
      call move_alloc(tmp, array)
    end subroutine grow
  end subroutine reserve_list

  !> All particles b (and mirror images) with |p - r_b| < radius, except the
  !> query particle `self` itself (pass 0 when the query is not a particle).
  !> `list` is reset first and grows as needed.
  !>
  !> Pair mode (`h_self` and `support` present; the grid built with h):
  !> instead all b with |p - r_b| < support max(h_self, h_b), the
  !> neighbours of a symmetric force loop; `radius` is then ignored.
  subroutine find_neighbours(grid, p, radius, self, list, h_self, support)
    type(cell_grid_t), intent(in) :: grid
    real(dp), intent(in) :: p(3)
    real(dp), intent(in) :: radius
    integer, intent(in) :: self
    type(neighbour_list_t), intent(inout) :: list
    real(dp), intent(in), optional :: h_self, support
    real(dp) :: search_radius
    logical :: pair_mode
    integer :: noptions(3), side(2, 3), i1, i2, i3, axis, flip
    real(dp) :: query(3), wall

    list%count = 0
    pair_mode = present(h_self) .and. present(support)
    search_radius = radius
    if (pair_mode) search_radius = support*max(h_self, grid%h_max)
    noptions = 1
    side = 0
    do axis = 1, grid%ndim
      if (.not. grid%mirror(axis)) cycle
      if (p(axis) - grid%lower(axis) < search_radius) then
        noptions(axis) = 2
        side(2, axis) = -1
      else if (grid%upper(axis) - p(axis) < search_radius) then
        noptions(axis) = 2
        side(2, axis) = 1
      end if
    end do

    do i3 = 1, noptions(3)
      do i2 = 1, noptions(2)
        do i1 = 1, noptions(1)
          query = p
          flip = 0
          call mirror_axis(1, side(i1, 1))
          call mirror_axis(2, side(i2, 2))
          call mirror_axis(3, side(i3, 3))
          if (pair_mode) then
            call search_around(grid, query, search_radius, self, flip, list, &
                               h_self, support)
          else
            call search_around(grid, query, search_radius, self, flip, list)
          end if
        end do
      end do
    end do

  contains

    subroutine mirror_axis(ax, which)
      integer, intent(in) :: ax, which
      if (which == 0) return
      if (which < 0) then
        wall = grid%lower(ax)
      else
        wall = grid%upper(ax)
      end if
      query(ax) = 2.0_dp*wall - p(ax)
      flip = ior(flip, ishft(1, ax - 1))
    end subroutine mirror_axis

  end subroutine find_neighbours

  !> Append the particles within `radius` of `query`; for mirrored queries
  !> the stored separation is that between the real query and the image.
  subroutine search_around(grid, query, radius, self, flip, list, h_self, support)
    type(cell_grid_t), intent(in) :: grid
    real(dp), intent(in) :: query(3)
    real(dp), intent(in) :: radius
    integer, intent(in) :: self, flip
    type(neighbour_list_t), intent(inout) :: list
    real(dp), intent(in), optional :: h_self, support
    integer :: centre(3), first(3), last(3), reach, axis
    integer :: cy, cz, wx, wy, wz, c, k_first, k_last, ndim, kept
    integer(c_long) :: stride
    integer :: row_first, row_last, piece_first, piece_last
    real(dp) :: radius2, sign_flip(3), gap(3), own_reach
    real(dp) :: shifted(3), two_over_length(3), search_radius, half_chord
    logical :: minimum_image(3)
    integer(c_int) :: wrap(3)
    logical :: pair_mode, whole_axis(3)

    ndim = grid%ndim
    two_over_length = 2.0_dp/grid%box_length
    pair_mode = present(h_self)
    own_reach = 0.0_dp
    call cell_coordinates(grid, query, centre)
    search_radius = radius
    if (pair_mode) then
      own_reach = support*h_self
      ! Only particles of cells whose support reaches this cell can pair
      ! with the query (cell_reach_h), so the search stays local where h is small.
      if (allocated(grid%cell_reach_h)) search_radius = min(radius, support* &
        max(h_self, grid%cell_reach_h(1 + centre(1) + grid%ncell(1)*(centre(2) &
                                       + grid%ncell(2)*centre(3)))))
    end if
    radius2 = search_radius*search_radius
    first = 0
    last = 0
    whole_axis = .false.
    gap = 0.0_dp
    do axis = 1, ndim
      reach = ceiling(search_radius*grid%inverse_cell_size(axis))
      if (grid%periodic(axis)) then
        ! Whether the search spans the whole axis decides the order of the
        ! cells and how separations are wrapped, so it follows `radius`
        ! (in pair mode from h_self and the largest h of the whole set),
        ! not the local reach map: a grid over part of the set (one rank
        ! and its halo) then lists neighbours in the same order.
        if (2*ceiling(radius*grid%inverse_cell_size(axis)) + 1 >= grid%ncell(axis)) then
          whole_axis(axis) = .true.
          first(axis) = 0
          last(axis) = grid%ncell(axis) - 1
        else
          first(axis) = centre(axis) - reach
          last(axis) = centre(axis) + reach
        end if
      else
        first(axis) = max(0, centre(axis) - reach)
        last(axis) = min(grid%ncell(axis) - 1, centre(axis) + reach)
      end if
    end do
    minimum_image = grid%periodic .and. whole_axis
    wrap = merge(1_c_int, 0_c_int, minimum_image)
    stride = size(grid%x_sorted, 1)
    sign_flip = 1.0_dp
    do axis = 1, 3
      if (btest(flip, axis - 1)) sign_flip(axis) = -1.0_dp
    end do

    ! Whole slabs and rows of cells beyond the search radius are skipped.
    ! On a periodic axis the image of a wrapped cell is a constant shift of
    ! the query for all its particles; only where the search spans the whole
    ! axis is the minimum image taken per particle.
    shifted = query
    do cz = first(3), last(3)
      wz = wrap_cell(3, cz)
      if (ndim >= 3) gap(3) = cell_gap(3, cz)
      if (gap(3)**2 >= radius2) cycle
      shifted(3) = query(3) - cell_shift(3, cz, wz)
      do cy = first(2), last(2)
        wy = wrap_cell(2, cy)
        if (ndim >= 2) gap(2) = cell_gap(2, cy)
        if (gap(2)**2 + gap(3)**2 >= radius2) cycle
        shifted(2) = query(2) - cell_shift(2, cy, wy)
        ! The cells of this row that the sphere reaches form one run of cx;
        ! their particles are contiguous in slot order, except where the run
        ! wraps around a periodic axis (then up to three pieces, each with its
        ! own image shift).  In pair mode a cell may hold no particle whose
        ! support reaches the query: its particles fail the test below.
        if (whole_axis(1)) then
          row_first = first(1)
          row_last = last(1)
        else
          ! The sphere meets this row where |x - query| < half_chord.  The
          ! chord is widened by a relative 1e-12 against rounding: a cell too
          ! many only adds candidates that fail the distance test.
          half_chord = sqrt(radius2 - gap(2)**2 - gap(3)**2)*(1.0_dp + 1.0e-12_dp)
          row_first = max(first(1), floor((query(1) - half_chord - grid%origin(1))* &
                                          grid%inverse_cell_size(1)))
          row_last = min(last(1), floor((query(1) + half_chord - grid%origin(1))* &
                                        grid%inverse_cell_size(1)))
        end if
        piece_first = row_first
        do while (piece_first <= row_last)
          wx = wrap_cell(1, piece_first)
          ! This piece ends where the wrapped index would jump back.
          piece_last = min(row_last, piece_first + (grid%ncell(1) - 1 - wx))
          shifted(1) = query(1) - cell_shift(1, piece_first, wx)
          c = 1 + wx + grid%ncell(1)*(wy + grid%ncell(2)*wz)
          k_first = grid%cell_start(c)
          k_last = grid%cell_start(c + piece_last - piece_first + 1) - 1
          if (k_last >= k_first) then
            ! Room for the run and 8 more: the scan stores whole vectors.
            if (list%count + (k_last - k_first + 1) + 8 > size(list%index)) &
              call reserve_list(list, 2*(list%count + k_last - k_first + 1) + 64)
            if (pair_mode) then
              kept = sph_scan_run(k_first, k_last, grid%x_sorted, stride, grid%reach_squared, &
                                  1_c_int, shifted, wrap, grid%box_length, two_over_length, &
                                  radius2, own_reach**2, grid%members, self, flip, sign_flip, &
                                  list%index(list%count + 1:), list%slot(list%count + 1:), &
                                  list%flip(list%count + 1:), list%dx(list%count + 1:, 1), &
                                  list%dx(list%count + 1:, 2), list%dx(list%count + 1:, 3), &
                                  list%r(list%count + 1:))
            else
              ! reach_squared is not read outside pair searches.
              kept = sph_scan_run(k_first, k_last, grid%x_sorted, stride, grid%x_sorted, &
                                  0_c_int, shifted, wrap, grid%box_length, two_over_length, &
                                  radius2, 0.0_dp, grid%members, self, flip, sign_flip, &
                                  list%index(list%count + 1:), list%slot(list%count + 1:), &
                                  list%flip(list%count + 1:), list%dx(list%count + 1:, 1), &
                                  list%dx(list%count + 1:, 2), list%dx(list%count + 1:, 3), &
                                  list%r(list%count + 1:))
            end if
            list%count = list%count + kept
          end if
          piece_first = piece_last + 1
        end do
      end do
    end do

  contains

    !> Distance along one axis from the query to an (unwrapped) cell.
    pure real(dp) function cell_gap(ax, cell)
      integer, intent(in) :: ax, cell
      real(dp) :: low, high
      cell_gap = 0.0_dp
      if (whole_axis(ax)) return
      low = grid%origin(ax) + cell*grid%cell_size(ax)
      high = low + grid%cell_size(ax)
      cell_gap = max(0.0_dp, low - query(ax), query(ax) - high)
    end function cell_gap

    !> Offset of the periodic image that an unwrapped cell index stands for.
    pure real(dp) function cell_shift(ax, cell, wrapped)
      integer, intent(in) :: ax, cell, wrapped
      cell_shift = 0.0_dp
      if (grid%periodic(ax) .and. .not. whole_axis(ax)) then
        ! cell - wrapped is -ncell, 0 or ncell (see wrap_cell).
        if (cell < wrapped) then
          cell_shift = -grid%box_length(ax)
        else if (cell > wrapped) then
          cell_shift = grid%box_length(ax)
        end if
      end if
    end function cell_shift

    pure integer function wrap_cell(ax, cell)
      integer, intent(in) :: ax, cell
      ! A search spans less than one period (else whole_axis), so one
      ! addition or subtraction wraps it: no integer division per row.
      wrap_cell = cell
      if (grid%periodic(ax)) then
        if (cell < 0) then
          wrap_cell = cell + grid%ncell(ax)
        else if (cell >= grid%ncell(ax)) then
          wrap_cell = cell - grid%ncell(ax)
        end if
      end if
    end function wrap_cell

  end subroutine search_around

  !> Integer cell coordinates of a point (wrapped or clamped to the grid).
  pure subroutine cell_coordinates(grid, p, coord)
    type(cell_grid_t), intent(in) :: grid
    real(dp), intent(in) :: p(:)
    integer, intent(out) :: coord(3)
    integer :: axis
    real(dp) :: s
    coord = 0
    do axis = 1, grid%ndim
      s = (p(axis) - grid%origin(axis))*grid%inverse_cell_size(axis)
      s = max(min(s, 2.0e9_dp), -2.0e9_dp)
      coord(axis) = floor(s)
      if (grid%periodic(axis)) then
        coord(axis) = modulo(coord(axis), grid%ncell(axis))
      else
        coord(axis) = min(max(coord(axis), 0), grid%ncell(axis) - 1)
      end if
    end do
  end subroutine cell_coordinates

  pure integer function linear_cell(grid, coord)
    type(cell_grid_t), intent(in) :: grid
    integer, intent(in) :: coord(3)
    linear_cell = 1 + coord(1) + grid%ncell(1)*(coord(2) + grid%ncell(2)*coord(3))
  end function linear_cell

  !> Map positions on periodic axes back into [lower, upper).
  subroutine wrap_periodic(opt, n, x)
    type(sph_options_t), intent(in) :: opt
    integer, intent(in) :: n
    real(dp), intent(inout) :: x(:, :)
    integer :: axis, i
    real(dp) :: length
    do axis = 1, opt%ndim
      if (opt%boundary(axis) /= BOUNDARY_PERIODIC) cycle
      length = opt%upper(axis) - opt%lower(axis)
      !$omp parallel do schedule(static)
      do i = 1, n
        if (x(axis, i) < opt%lower(axis) .or. x(axis, i) >= opt%upper(axis)) then
          x(axis, i) = opt%lower(axis) + modulo(x(axis, i) - opt%lower(axis), length)
          if (x(axis, i) >= opt%upper(axis)) x(axis, i) = opt%lower(axis)
        end if
      end do
      !$omp end parallel do
    end do
  end subroutine wrap_periodic

  !> Room for at least `length` elements (kept when it is already there).
  subroutine ensure_size_real(array, length, alloc_stat)
    real(dp), allocatable, intent(inout) :: array(:)
    integer, intent(in) :: length
    integer, intent(out) :: alloc_stat
    alloc_stat = 0
    if (allocated(array)) then
      if (size(array) >= length) return
      deallocate (array)
    end if
    allocate (array(max(length, 1)), stat=alloc_stat)
  end subroutine ensure_size_real

  subroutine ensure_size_integer(array, length, alloc_stat)
    integer, allocatable, intent(inout) :: array(:)
    integer, intent(in) :: length
    integer, intent(out) :: alloc_stat
    alloc_stat = 0
    if (allocated(array)) then
      if (size(array) >= length) return
      deallocate (array)
    end if
    allocate (array(max(length, 1)), stat=alloc_stat)
  end subroutine ensure_size_integer
end module sph_neighbours
