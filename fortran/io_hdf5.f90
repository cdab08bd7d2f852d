!> Snapshots in the SWIFT/GADGET HDF5 layout, as `sphbench/snapshot.py`
!> writes them (used by the sphcore program only; f2py never sees it).
!>
!> `/Header` carries BoxSize, NumPart_ThisFile, NumPart_Total,
!> NumPart_Total_HighWord, MassTable, Time, Redshift, Scale-factor,
!> Dimension, NumFilesPerSnapshot and Flag_Entropy_ICs (Time, Redshift,
!> Scale-factor and Dimension as one-element arrays, as SWIFT writes them);
!> `/Units` the unit system (code units: 1 in cgs), `/Cosmology` a
!> non-cosmological run, `/Code` the writer, `/Parameters` one attribute per
!> run parameter and `/PartType0` the particle fields, each with SWIFT's
!> unit attributes (`U_L exponent` ...; the SWIFT snapshot format as
!> documented by SWIFT and read by swiftsimio).  Coordinates, Velocities
!> and Acceleration always have three columns (zero-padded in 1D and 2D).
!> h5py writes C-ordered (n, 3) arrays, which Fortran sees as (3, n): this
!> module keeps particle vectors as x(ndim, n), the core's layout.
!>
!> A snapshot of sphcore also holds the whole integrator state, so that a
!> run restarted from it continues bit for bit: the derivative fields of
!> the last evaluation (Acceleration, InternalEnergyRate,
!> VelocityDivergence, GradHTerm, SoundSpeed), ConductivityAlpha, and in
!> `/RestartData` the step count, the time-step limits of the last step and
!> the output schedule.  A special-relativistic snapshot adds the evolved
!> variables CanonicalMomentum (S, three columns) and CanonicalEnergy
!> (epsilon), both per baryon (Rosswog 2010); its Masses are then the baryon
!> numbers and its Density the computing-frame density N.
!>
!> A snapshot is written under a temporary name in the same directory and
!> renamed into place (C's `rename`, atomic on POSIX), so a killed run never
!> leaves a truncated file under the final name.  Every routine returns a
!> status (`SPH_OK` on success) and a message; none stops the process.
module sph_io_hdf5
  use, intrinsic :: iso_c_binding, only: c_char, c_int, c_null_char, c_ptr, c_loc
  use sph_kinds, only: dp, i4, i8
  use sph_errors, only: SPH_OK, SPH_ERR_INPUT, SPH_ERR_MEMORY, set_error
  use hdf5, only: hid_t, hsize_t, size_t, h5open_f, h5eset_auto_f, h5fis_hdf5_f, &
                  h5fopen_f, h5fcreate_f, h5fclose_f, H5F_ACC_RDONLY_F, H5F_ACC_TRUNC_F, &
                  h5gopen_f, h5gcreate_f, h5gclose_f, h5lexists_f, &
                  h5dopen_f, h5dcreate_f, h5dclose_f, h5dread_f, h5dwrite_f, h5dget_space_f, &
                  h5aopen_f, h5acreate_f, h5aclose_f, h5aread_f, h5awrite_f, h5aexists_f, &
                  h5aget_space_f, h5screate_f, h5screate_simple_f, h5sclose_f, &
                  h5sget_simple_extent_ndims_f, h5sget_simple_extent_dims_f, &
                  h5sget_simple_extent_npoints_f, H5S_SCALAR_F, h5sselect_hyperslab_f, &
                  H5S_SELECT_SET_F, &
                  h5tcopy_f, h5tset_size_f, h5tset_strpad_f, h5tclose_f, H5T_FORTRAN_S1, &
                  h5aget_type_f, h5tget_size_f, &
                  H5T_STR_NULLTERM_F, H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, H5T_STD_I32LE, &
                  H5T_STD_I64LE, H5T_STD_U64LE, h5kind_to_type, H5_INTEGER_KIND
  implicit none
  private

  !> Scalars of the run needed to continue it exactly (`/RestartData`).
  type, public :: restart_data_t
    integer(i8) :: steps = 0                 !< Step: steps taken since the start
    real(dp) :: dt_courant = 0.0_dp          !< TimeStepCourant of the last evaluation
    real(dp) :: dt_force = 0.0_dp            !< TimeStepForce of the last evaluation
    integer(i8) :: next_output = 0           !< NextOutputIndex k (output time k * interval)
    integer(i8) :: next_snapshot = 0         !< NextSnapshotNumber
    real(dp) :: initial_energy = 0.0_dp      !< InitialEnergy (reference of the log)
    real(dp) :: dt_gravity = huge(1.0_dp)    !< TimeStepGravity (optional; none: no limit)
    real(dp) :: potential_energy = 0.0_dp    !< PotentialEnergy of the last evaluation (optional)
    !> AbsorbedTotals (optional): what the GR accretion radius removed so far,
    !> (baryon number, sum nu epsilon, sum nu S (3), sum nu x cross S (3)).
    real(dp) :: absorbed(8) = 0.0_dp
    !> RunSignature: the options that shape the evolution, as 'key=value;...'
    !> (optional; compared on a restart).
    character(len=:), allocatable :: signature
  end type restart_data_t

  !> Particle data of one snapshot, in the core's layout.
  type, public :: snapshot_t
    integer :: ndim = 0                      !< spatial dimension (Header/Dimension)
    integer :: n = 0                         !< number of gas particles (PartType0)
    real(dp) :: time = 0.0_dp                !< Header/Time
    real(dp) :: box_size(3) = 1.0_dp         !< Header/BoxSize
    real(dp), allocatable :: x(:, :)         !< (ndim, n) Coordinates
    real(dp), allocatable :: v(:, :)         !< (ndim, n) Velocities
    real(dp), allocatable :: mass(:)         !< Masses
    real(dp), allocatable :: rho(:)          !< Density
    real(dp), allocatable :: u(:)            !< InternalEnergy
    real(dp), allocatable :: h(:)            !< SmoothingLength
    real(dp), allocatable :: pressure(:)     !< Pressure (0 when absent)
    real(dp), allocatable :: alpha(:)        !< ViscosityAlpha (1 when absent)
    integer, allocatable :: frozen(:)        !< IsBoundary (0 when absent)
    integer(i8), allocatable :: ids(:)       !< ParticleIDs (1..n when absent)
    ! The integrator state beyond the fields above (written with has_restart_data).
    real(dp), allocatable :: acc(:, :)       !< (ndim, n) Acceleration
    real(dp), allocatable :: dudt(:)         !< InternalEnergyRate
    real(dp), allocatable :: divv(:)         !< VelocityDivergence
    real(dp), allocatable :: omega(:)        !< GradHTerm (Omega of the grad-h terms)
    real(dp), allocatable :: sound_speed(:)  !< SoundSpeed
    real(dp), allocatable :: alpha_u(:)      !< ConductivityAlpha
    !> True when the file holds all of the fields just above and /RestartData.
    logical :: has_restart_data = .false.
    ! The evolved variables of the special-relativistic core (Rosswog 2010):
    ! canonical momentum and energy per baryon; Masses then hold the baryon
    ! numbers nu and Density the computing-frame N.
    real(dp), allocatable :: momentum(:, :)  !< (ndim, n) CanonicalMomentum S
    real(dp), allocatable :: energy(:)       !< CanonicalEnergy epsilon
    !> True when the file holds CanonicalMomentum and CanonicalEnergy.
    logical :: relativistic = .false.
    !> Gravitational potential per unit mass (PartType0/Potentials; 0 when absent).
    real(dp), allocatable :: potential(:)
    ! Sinks (point masses, PartType5): Coordinates, Velocities, Masses
    ! (required), AccretionRadii, Softenings, AngularMomenta (spin),
    ! Acceleration, Potentials, ParticleIDs (optional; zeros, 1..ns).
    integer :: ns = 0
    real(dp), allocatable :: sink_x(:, :), sink_v(:, :), sink_acc(:, :), sink_spin(:, :)
    real(dp), allocatable :: sink_torque(:, :)   !< PendingTorques (couple of the last accretions)
    real(dp), allocatable :: sink_mass(:), sink_radius(:), sink_softening(:), sink_potential(:)
    integer(i8), allocatable :: sink_ids(:)
    type(restart_data_t) :: restart
  end type snapshot_t

  integer, parameter :: PARAM_REAL = 1, PARAM_INTEGER = 2, PARAM_TEXT = 3, PARAM_REALS = 4

  type :: param_entry_t
    character(len=:), allocatable :: name
    integer :: kind = 0
    real(dp), allocatable :: reals(:)
    integer :: int_value = 0
    character(len=:), allocatable :: text
  end type param_entry_t

  !> Run parameters written as attributes of `/Parameters`.
  type, public :: snapshot_params_t
    private
    integer :: count = 0
    type(param_entry_t), allocatable :: entries(:)
  end type snapshot_params_t

  !> Add one parameter (real, integer, text or real vector) to a list.
  interface param_add
    module procedure param_add_real, param_add_integer, param_add_text, param_add_reals
  end interface param_add

  !> Gas particles first .. first + count - 1 of a file (read), or the rows
  !> first .. of a dataset of `total` rows written in parts, the first of
  !> which `creates` the datasets (it may hold no rows).
  type :: particle_range_t
    integer :: first = 1
    integer :: count = 0
    integer :: total = 0
    logical :: creates = .true.
  end type particle_range_t

  !> A snapshot written in parts (begin_snapshot, add_snapshot_rows,
  !> end_snapshot): the header, sinks and restart data with the first part,
  !> then the gas rows of each part after the last, so that no process needs
  !> to hold every particle at once.
  type, public :: snapshot_writer_t
    private
    integer(hid_t) :: file_id = -1
    character(len=:), allocatable :: path, temporary
    integer :: total = 0, written = 0
    logical :: relativistic = .false., has_restart_data = .false., has_potential = .false.
  end type snapshot_writer_t

  public :: read_snapshot, write_snapshot, param_add, begin_snapshot, add_snapshot_rows, &
            end_snapshot

  !> Longest path handled (temporary names included).
  integer, parameter :: PATH_LEN = 4096

  interface
    function c_rename(old_name, new_name) bind(c, name='rename') result(res)
      import :: c_char, c_int
      character(kind=c_char), intent(in) :: old_name(*), new_name(*)
      integer(c_int) :: res
    end function c_rename
    function c_remove(name) bind(c, name='remove') result(res)
      import :: c_char, c_int
      character(kind=c_char), intent(in) :: name(*)
      integer(c_int) :: res
    end function c_remove
    function c_getpid() bind(c, name='getpid') result(pid)
      import :: c_int
      integer(c_int) :: pid
    end function c_getpid
  end interface

  logical, save :: library_open = .false.

contains

  ! ---------------------------------------------------------------- reading

  !> Read the gas particles (PartType0) and the header of a snapshot or an
  !> initial-conditions file.  Coordinates, Velocities, InternalEnergy,
  !> SmoothingLength and Density are required; Masses may instead come from
  !> Header/MassTable(1); Pressure, ViscosityAlpha, IsBoundary and
  !> ParticleIDs are optional.  A file without Header/Dimension is 3D.
  !> With `part` and `parts`: only the gas particles of part `part` (0 ..
  !> parts - 1) of parts equal contiguous shares of the file (the first
  !> floor(n part / parts) are another part's), so that each MPI rank holds
  !> only its share; `total` is then the file's gas particle count.  Sinks
  !> and the header are read whole.
  subroutine read_snapshot(path, snap, status, message, part, parts, total)
    character(len=*), intent(in) :: path
    type(snapshot_t), intent(out) :: snap
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer, intent(in), optional :: part, parts
    integer, intent(out), optional :: total
    type(particle_range_t) :: share
    integer(hid_t) :: file_id, header, gas
    integer(hsize_t) :: dims(2)
    integer :: err, rank, ncol
    logical :: exists, is_hdf5, found
    real(dp) :: box(3), mass_table(6)
    integer(i8) :: counts(6)
    integer :: dim_value(1), nvalues, a
    real(dp), allocatable :: vectors(:, :)

    status = SPH_OK
    message = ''
    file_id = -1
    header = -1
    gas = -1
    inquire (file=path, exist=exists)
    if (.not. exists) then
      call set_error(status, message, SPH_ERR_INPUT, 'no such file: '//trim(path))
      return
    end if
    call open_library(status, message)
    if (status /= SPH_OK) return
    call h5fis_hdf5_f(path, is_hdf5, err)
    if (err < 0 .or. .not. is_hdf5) then
      call set_error(status, message, SPH_ERR_INPUT, 'not an HDF5 file: '//trim(path))
      return
    end if
    call h5fopen_f(path, H5F_ACC_RDONLY_F, file_id, err)
    if (err < 0) then
      call set_error(status, message, SPH_ERR_INPUT, 'cannot open HDF5 file '//trim(path))
      return
    end if

    reading: block
      call open_group(file_id, 'Header', header, path, status, message)
      if (status /= SPH_OK) exit reading
      call open_group(file_id, 'PartType0', gas, path, status, message)
      if (status /= SPH_OK) exit reading

      ! Header: Dimension (3 if absent), Time, BoxSize (scalar or 3 values).
      dim_value = 3
      call get_attribute_int(header, 'Dimension', dim_value, nvalues, found, status, message)
      if (status /= SPH_OK) exit reading
      if (found .and. nvalues /= 1) then
        call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                       ': Header/Dimension must be a single integer')
        exit reading
      end if
      snap%ndim = dim_value(1)
      if (snap%ndim < 1 .or. snap%ndim > 3) then
        call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                       ': Header/Dimension must be 1, 2 or 3')
        exit reading
      end if
      box = 0.0_dp
      call get_attribute_real(header, 'Time', box(1:1), nvalues, found, status, message)
      if (status /= SPH_OK) exit reading
      if (found) snap%time = box(1)
      box = 1.0_dp
      call get_attribute_real(header, 'BoxSize', box, nvalues, found, status, message)
      if (status /= SPH_OK) exit reading
      if (found .and. nvalues == 1) box(2:3) = box(1)
      snap%box_size = box

      ! The particle number from the coordinates, checked against the header.
      call dataset_shape(gas, 'Coordinates', path, rank, dims, status, message)
      if (status /= SPH_OK) exit reading
      if (rank == 1 .and. snap%ndim == 1) then
        ncol = 1
        snap%n = int(dims(1))
      else if (rank == 2) then
        ncol = int(dims(1))
        snap%n = int(dims(2))
      else
        call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                       ': PartType0/Coordinates must have shape (n, 3)')
        exit reading
      end if
      if (ncol < snap%ndim) then
        call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                       ': PartType0/Coordinates has fewer columns than Header/Dimension')
        exit reading
      end if
      if (snap%n < 0) then
        call set_error(status, message, SPH_ERR_INPUT, trim(path)//': no gas particles')
        exit reading
      end if
      counts = -1
      call get_attribute_i8(header, 'NumPart_ThisFile', counts, nvalues, found, status, message)
      if (status /= SPH_OK) exit reading
      if (found .and. counts(1) /= int(snap%n, i8)) then
        call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                       ': Header/NumPart_ThisFile(0) differs from the length of Coordinates')
        exit reading
      end if
      ! The share to read; every check of a dataset's length is against the
      ! file's n, then snap%n becomes the share's.
      if (present(total)) total = snap%n
      share%first = 1
      share%count = snap%n
      if (present(part) .and. present(parts)) then
        share%first = int(int(snap%n, i8)*part/parts) + 1
        share%count = int(int(snap%n, i8)*(part + 1)/parts) - share%first + 1
      end if

      call read_vectors(gas, 'Coordinates', ncol, snap%n, vectors, path, status, message, share)
      if (status /= SPH_OK) exit reading
      snap%x = vectors(1:snap%ndim, :)
      call read_vectors(gas, 'Velocities', ncol, snap%n, vectors, path, status, message, share)
      if (status /= SPH_OK) exit reading
      snap%v = vectors(1:snap%ndim, :)

      call read_reals(gas, 'InternalEnergy', snap%n, snap%u, .true., found, path, status, &
                      message, share)
      call read_reals(gas, 'SmoothingLength', snap%n, snap%h, .true., found, path, status, &
                      message, share)
      call read_reals(gas, 'Density', snap%n, snap%rho, .true., found, path, status, message, &
                      share)
      call read_reals(gas, 'Masses', snap%n, snap%mass, .false., found, path, status, message, &
                      share)
      if (status /= SPH_OK) exit reading
      if (.not. found) then
        mass_table = 0.0_dp
        call get_attribute_real(header, 'MassTable', mass_table, nvalues, found, status, message)
        if (status /= SPH_OK) exit reading
        if (.not. (found .and. mass_table(1) > 0.0_dp)) then
          call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                         ': no PartType0/Masses and no positive Header/MassTable(0)')
          exit reading
        end if
        allocate (snap%mass(share%count), source=mass_table(1))
      end if
      call read_reals(gas, 'Pressure', snap%n, snap%pressure, .false., found, path, status, &
                      message, share)
      if (status == SPH_OK .and. .not. found) allocate (snap%pressure(share%count), source=0.0_dp)
      call read_reals(gas, 'ViscosityAlpha', snap%n, snap%alpha, .false., found, path, status, &
                      message, share)
      if (status == SPH_OK .and. .not. found) allocate (snap%alpha(share%count), source=1.0_dp)
      call read_ints(gas, 'IsBoundary', snap%n, snap%frozen, found, path, status, message, &
                     share)
      if (status == SPH_OK .and. .not. found) allocate (snap%frozen(share%count), source=0)
      call read_ids(gas, 'ParticleIDs', snap%n, snap%ids, found, path, status, message, share)
      if (status == SPH_OK .and. .not. found) &
        snap%ids = [(int(a, i8), a=share%first, share%first + share%count - 1)]
      if (status /= SPH_OK) exit reading
      call read_relativistic(gas, ncol, snap, path, status, message, share)
      if (status /= SPH_OK) exit reading
      call read_reals(gas, 'Potentials', snap%n, snap%potential, .false., found, path, status, &
                      message, share)
      if (status == SPH_OK .and. .not. found) &
        allocate (snap%potential(share%count), source=0.0_dp)
      call read_sinks(file_id, ncol, snap, path, status, message)
      if (status /= SPH_OK) exit reading
      if (snap%n == 0 .and. snap%ns == 0) then
        call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                       ': no gas particles (PartType0) and no sinks (PartType5)')
        exit reading
      end if
      call read_restart_data(file_id, gas, ncol, snap, path, status, message, share)
      ! From here on the snapshot holds the share.
      snap%n = share%count
    end block reading

    if (gas >= 0) call h5gclose_f(gas, err)
    if (header >= 0) call h5gclose_f(header, err)
    call h5fclose_f(file_id, err)
    if (status == SPH_OK .and. err < 0) &
      call set_error(status, message, SPH_ERR_INPUT, 'cannot close '//trim(path))
  end subroutine read_snapshot

  !> The evolved variables of a special-relativistic snapshot, when the file
  !> holds them: CanonicalMomentum and CanonicalEnergy (both or neither).
  subroutine read_relativistic(gas, ncol, snap, path, status, message, share)
    integer(hid_t), intent(in) :: gas
    integer, intent(in) :: ncol
    type(snapshot_t), intent(inout) :: snap
    character(len=*), intent(in) :: path
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    type(particle_range_t), intent(in) :: share
    logical :: has_momentum, has_energy, found
    integer :: err
    real(dp), allocatable :: vectors(:, :)

    snap%relativistic = .false.
    if (status /= SPH_OK) return
    call h5lexists_f(gas, 'CanonicalMomentum', has_momentum, err)
    if (err < 0) has_momentum = .false.
    call h5lexists_f(gas, 'CanonicalEnergy', has_energy, err)
    if (err < 0) has_energy = .false.
    if (.not. (has_momentum .or. has_energy)) return
    if (.not. has_momentum) then
      call set_error(status, message, SPH_ERR_INPUT, trim(path)//': PartType0/'// &
                     'CanonicalEnergy without PartType0/CanonicalMomentum')
      return
    end if
    if (.not. has_energy) then
      call set_error(status, message, SPH_ERR_INPUT, trim(path)//': PartType0/'// &
                     'CanonicalMomentum without PartType0/CanonicalEnergy')
      return
    end if
    call read_vectors(gas, 'CanonicalMomentum', ncol, snap%n, vectors, path, status, message, &
                      share)
    if (status /= SPH_OK) return
    snap%momentum = vectors(1:snap%ndim, :)
    call read_reals(gas, 'CanonicalEnergy', snap%n, snap%energy, .true., found, path, &
                    status, message, share)
    snap%relativistic = status == SPH_OK
  end subroutine read_relativistic

  !> The sinks of PartType5, when the file has that group: Coordinates,
  !> Velocities and Masses required, the rest optional.
  subroutine read_sinks(file_id, ncol, snap, path, status, message)
    integer(hid_t), intent(in) :: file_id
    integer, intent(in) :: ncol
    type(snapshot_t), intent(inout) :: snap
    character(len=*), intent(in) :: path
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer(hid_t) :: group
    integer(hsize_t) :: dims(2)
    logical :: exists, found
    integer :: err, rank, ns, sink_columns, a, k
    real(dp), allocatable :: vectors(:, :)

    snap%ns = 0
    allocate (snap%sink_x(snap%ndim, 0), snap%sink_v(snap%ndim, 0), snap%sink_acc(snap%ndim, 0), &
              snap%sink_spin(3, 0), snap%sink_torque(3, 0), snap%sink_mass(0), &
              snap%sink_radius(0), snap%sink_softening(0), snap%sink_potential(0), &
              snap%sink_ids(0))
    if (status /= SPH_OK) return
    call h5lexists_f(file_id, 'PartType5', exists, err)
    if (err < 0 .or. .not. exists) return
    call open_group(file_id, 'PartType5', group, path, status, message)
    if (status /= SPH_OK) return
    sinks: block
      call dataset_shape(group, 'Coordinates', path, rank, dims, status, message)
      if (status /= SPH_OK) exit sinks
      if (rank /= 2 .or. int(dims(1)) < snap%ndim) then
        call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                       ': PartType5/Coordinates must have shape (n, 3)')
        exit sinks
      end if
      sink_columns = int(dims(1))
      ns = int(dims(2))
      deallocate (snap%sink_x, snap%sink_v, snap%sink_acc, snap%sink_spin, snap%sink_torque, &
                  snap%sink_mass, snap%sink_radius, snap%sink_softening, snap%sink_potential, &
                  snap%sink_ids)
      call read_vectors(group, 'Coordinates', sink_columns, ns, vectors, path, status, message)
      if (status /= SPH_OK) exit sinks
      snap%sink_x = vectors(1:snap%ndim, :)
      call read_vectors(group, 'Velocities', sink_columns, ns, vectors, path, status, message)
      if (status /= SPH_OK) exit sinks
      snap%sink_v = vectors(1:snap%ndim, :)
      call read_reals(group, 'Masses', ns, snap%sink_mass, .true., found, path, status, message)
      call read_reals(group, 'AccretionRadii', ns, snap%sink_radius, .false., found, path, &
                      status, message)
      if (status == SPH_OK .and. .not. found) allocate (snap%sink_radius(ns), source=0.0_dp)
      call read_reals(group, 'Softenings', ns, snap%sink_softening, .false., found, path, &
                      status, message)
      if (status == SPH_OK .and. .not. found) allocate (snap%sink_softening(ns), source=0.0_dp)
      call read_reals(group, 'Potentials', ns, snap%sink_potential, .false., found, path, &
                      status, message)
      if (status == SPH_OK .and. .not. found) allocate (snap%sink_potential(ns), source=0.0_dp)
      call read_ids(group, 'ParticleIDs', ns, snap%sink_ids, found, path, status, message)
      if (status == SPH_OK .and. .not. found) snap%sink_ids = [(int(a, i8), a=1, ns)]
      if (status /= SPH_OK) exit sinks
      call h5lexists_f(group, 'AngularMomenta', exists, err)
      if (exists) then
        call read_vectors(group, 'AngularMomenta', 3, ns, vectors, path, status, message)
        if (status /= SPH_OK) exit sinks
        snap%sink_spin = vectors
      else
        allocate (snap%sink_spin(3, ns), source=0.0_dp)
      end if
      call h5lexists_f(group, 'PendingTorques', exists, err)
      if (exists) then
        call read_vectors(group, 'PendingTorques', 3, ns, vectors, path, status, message)
        if (status /= SPH_OK) exit sinks
        snap%sink_torque = vectors
      else
        allocate (snap%sink_torque(3, ns), source=0.0_dp)
      end if
      call h5lexists_f(group, 'Acceleration', exists, err)
      if (exists) then
        call read_vectors(group, 'Acceleration', sink_columns, ns, vectors, path, status, &
                          message)
        if (status /= SPH_OK) exit sinks
        snap%sink_acc = vectors(1:snap%ndim, :)
      else
        allocate (snap%sink_acc(snap%ndim, ns), source=0.0_dp)
      end if
      snap%ns = ns
    end block sinks
    call h5gclose_f(group, err)
    ! The dataset readers name PartType0; these datasets are of PartType5.
    k = index(message, 'PartType0/')
    if (status /= SPH_OK .and. k > 0) message(k:k + 9) = 'PartType5/'
  end subroutine read_sinks

  !> The integrator state of a sphcore snapshot, when the file holds it:
  !> the derivative fields and /RestartData (all or nothing).
  subroutine read_restart_data(file_id, gas, ncol, snap, path, status, message, share)
    integer(hid_t), intent(in) :: file_id, gas
    integer, intent(in) :: ncol
    type(snapshot_t), intent(inout) :: snap
    character(len=*), intent(in) :: path
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    type(particle_range_t), intent(in) :: share
    character(len=*), parameter :: fields(5) = [character(len=18) :: 'InternalEnergyRate', &
      'VelocityDivergence', 'GradHTerm', 'SoundSpeed', 'ConductivityAlpha']
    integer(hid_t) :: group
    logical :: exists, found
    integer :: err, nvalues, k
    real(dp) :: value(1), totals(8)
    integer(i8) :: counter(1)
    real(dp), allocatable :: vectors(:, :)

    snap%has_restart_data = .false.
    if (status /= SPH_OK) return
    call h5lexists_f(file_id, 'RestartData', exists, err)
    if (err < 0 .or. .not. exists) return
    call h5lexists_f(gas, 'Acceleration', exists, err)
    if (err < 0 .or. .not. exists) return
    do k = 1, size(fields)
      call h5lexists_f(gas, trim(fields(k)), exists, err)
      if (err < 0 .or. .not. exists) return
    end do

    call read_vectors(gas, 'Acceleration', ncol, snap%n, vectors, path, status, message, share)
    if (status /= SPH_OK) return
    snap%acc = vectors(1:snap%ndim, :)
    call read_reals(gas, 'InternalEnergyRate', snap%n, snap%dudt, .true., found, path, &
                    status, message, share)
    call read_reals(gas, 'VelocityDivergence', snap%n, snap%divv, .true., found, path, &
                    status, message, share)
    call read_reals(gas, 'GradHTerm', snap%n, snap%omega, .true., found, path, status, message, &
                    share)
    call read_reals(gas, 'SoundSpeed', snap%n, snap%sound_speed, .true., found, path, &
                    status, message, share)
    call read_reals(gas, 'ConductivityAlpha', snap%n, snap%alpha_u, .true., found, path, &
                    status, message, share)
    if (status /= SPH_OK) return

    call open_group(file_id, 'RestartData', group, path, status, message)
    if (status /= SPH_OK) return
    associate (r => snap%restart)
      call get_attribute_i8(group, 'Step', counter, nvalues, found, status, message)
      if (found) r%steps = counter(1)
      call require('Step')
      call get_attribute_real(group, 'TimeStepCourant', value, nvalues, found, status, message)
      if (found) r%dt_courant = value(1)
      call require('TimeStepCourant')
      call get_attribute_real(group, 'TimeStepForce', value, nvalues, found, status, message)
      if (found) r%dt_force = value(1)
      call require('TimeStepForce')
      call get_attribute_i8(group, 'NextOutputIndex', counter, nvalues, found, status, message)
      if (found) r%next_output = counter(1)
      call require('NextOutputIndex')
      call get_attribute_i8(group, 'NextSnapshotNumber', counter, nvalues, found, status, &
                            message)
      if (found) r%next_snapshot = counter(1)
      call require('NextSnapshotNumber')
      call get_attribute_real(group, 'InitialEnergy', value, nvalues, found, status, message)
      if (found) r%initial_energy = value(1)
      call require('InitialEnergy')
      call get_attribute_text(group, 'RunSignature', r%signature, found, status, message)
      ! Optional (absent in snapshots of runs without gravity).
      call get_attribute_real(group, 'TimeStepGravity', value, nvalues, found, status, message)
      if (found) r%dt_gravity = value(1)
      call get_attribute_real(group, 'PotentialEnergy', value, nvalues, found, status, message)
      if (found) r%potential_energy = value(1)
      call get_attribute_real(group, 'AbsorbedTotals', totals, nvalues, found, status, message)
      if (found .and. nvalues == size(r%absorbed)) r%absorbed = totals
      if (found .and. nvalues /= size(r%absorbed) .and. status == SPH_OK) &
        call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                       ': RestartData/AbsorbedTotals needs 8 values')
    end associate
    call h5gclose_f(group, err)
    snap%has_restart_data = status == SPH_OK

  contains

    subroutine require(name)
      character(len=*), intent(in) :: name
      if (status == SPH_OK .and. .not. found) call set_error(status, message, SPH_ERR_INPUT, &
        trim(path)//': no attribute RestartData/'//name)
    end subroutine require
  end subroutine read_restart_data

  subroutine open_group(loc, name, group, path, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name, path
    integer(hid_t), intent(out) :: group
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    logical :: exists
    integer :: err
    group = -1
    if (status /= SPH_OK) return
    call h5lexists_f(loc, name, exists, err)
    if (err < 0 .or. .not. exists) then
      call set_error(status, message, SPH_ERR_INPUT, trim(path)//': no group /'//name)
      return
    end if
    call h5gopen_f(loc, name, group, err)
    if (err < 0) then
      group = -1
      call set_error(status, message, SPH_ERR_INPUT, trim(path)//': cannot open group /'//name)
    end if
  end subroutine open_group

  !> Rank and Fortran-order dimensions (reversed from h5py's) of a dataset.
  subroutine dataset_shape(loc, name, path, rank, dims, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name, path
    integer, intent(out) :: rank
    integer(hsize_t), intent(out) :: dims(2)
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer(hid_t) :: dset, space
    integer(hsize_t) :: d(8), maxd(8)
    logical :: exists
    integer :: err
    rank = 0
    dims = 0
    if (status /= SPH_OK) return
    call h5lexists_f(loc, name, exists, err)
    if (err < 0 .or. .not. exists) then
      call set_error(status, message, SPH_ERR_INPUT, trim(path)//': no dataset PartType0/'//name)
      return
    end if
    call h5dopen_f(loc, name, dset, err)
    if (err < 0) then
      call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                     ': cannot open dataset PartType0/'//name)
      return
    end if
    call h5dget_space_f(dset, space, err)
    if (err >= 0) then
      call h5sget_simple_extent_ndims_f(space, rank, err)
      if (err >= 0 .and. rank >= 1 .and. rank <= 8) then
        call h5sget_simple_extent_dims_f(space, d(1:rank), maxd(1:rank), err)
        if (rank <= 2) dims(1:rank) = d(1:rank)
      end if
      call h5sclose_f(space, err)
    end if
    call h5dclose_f(dset, err)
    if (rank < 1) call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                                 ': cannot read the shape of PartType0/'//name)
  end subroutine dataset_shape

  !> Read a dataset into memory of the given type: whole, or with `share`
  !> its rows share%first .. (the last axis in Fortran order); the caller has
  !> checked its size against the buffer.
  subroutine read_dataset(loc, name, mem_type, buf, path, status, message, share)
    integer(hid_t), intent(in) :: loc, mem_type
    character(len=*), intent(in) :: name, path
    type(c_ptr), intent(in) :: buf
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    type(particle_range_t), intent(in), optional :: share
    integer(hid_t) :: dset, file_space, memory_space
    integer(hsize_t) :: dims(2), maxdims(2), offset(2), counts(2)
    type(c_ptr) :: address
    integer :: err, err_close, rank
    if (status /= SPH_OK) return
    address = buf
    if (present(share)) then
      if (share%count == 0) return      ! an empty share reads nothing
    end if
    call h5dopen_f(loc, name, dset, err)
    if (err >= 0 .and. present(share)) then
      ! A hyperslab of the rows: all columns of a (ncol, n) dataset.
      call h5dget_space_f(dset, file_space, err)
      if (err >= 0) call h5sget_simple_extent_ndims_f(file_space, rank, err)
      if (err >= 0 .and. (rank == 1 .or. rank == 2)) then
        call h5sget_simple_extent_dims_f(file_space, dims(1:rank), maxdims(1:rank), err)
        offset(1:rank) = 0
        counts(1:rank) = dims(1:rank)
        offset(rank) = int(share%first - 1, hsize_t)
        counts(rank) = int(share%count, hsize_t)
        if (err >= 0) call h5sselect_hyperslab_f(file_space, H5S_SELECT_SET_F, offset(1:rank), &
                                                 counts(1:rank), err)
        if (err >= 0) call h5screate_simple_f(rank, counts(1:rank), memory_space, err)
        if (err >= 0) then
          call h5dread_f(dset, mem_type, address, err, memory_space, file_space)
          call h5sclose_f(memory_space, err_close)
        end if
      else
        err = -1
      end if
      call h5sclose_f(file_space, err_close)
      call h5dclose_f(dset, err_close)
    else if (err >= 0) then
      call h5dread_f(dset, mem_type, address, err)
      call h5dclose_f(dset, err_close)
    end if
    if (err < 0) call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                                ': cannot read PartType0/'//name//' (wrong type?)')
  end subroutine read_dataset

  !> Check that dataset `name` holds n values (rank 1) or n rows of ncol.
  subroutine check_length(loc, name, ncol, n, path, found, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name, path
    integer, intent(in) :: ncol, n
    logical, intent(out) :: found
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer :: rank, err
    integer(hsize_t) :: dims(2)
    character(len=48) :: expected
    found = .false.
    if (status /= SPH_OK) return
    call h5lexists_f(loc, name, found, err)
    if (err < 0) found = .false.
    if (.not. found) return
    call dataset_shape(loc, name, path, rank, dims, status, message)
    if (status /= SPH_OK) return
    if (ncol == 0) then
      if (rank == 1 .and. dims(1) == int(n, hsize_t)) return
      write (expected, '(a,i0,a)') '(', n, ',)'
    else
      if (rank == 2 .and. dims(1) == int(ncol, hsize_t) .and. dims(2) == int(n, hsize_t)) return
      if (ncol == 1 .and. rank == 1 .and. dims(1) == int(n, hsize_t)) return
      write (expected, '(a,i0,a,i0,a)') '(', n, ', ', ncol, ')'
    end if
    call set_error(status, message, SPH_ERR_INPUT, trim(path)//': PartType0/'//name// &
                   ' must have shape '//trim(expected))
  end subroutine check_length

  !> n rows of ncol (n the dataset's length; with `share` only its rows).
  subroutine read_vectors(loc, name, ncol, n, values, path, status, message, share)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name, path
    integer, intent(in) :: ncol, n
    real(dp), allocatable, intent(inout) :: values(:, :)
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    type(particle_range_t), intent(in), optional :: share
    real(dp), allocatable, target :: buf(:, :)
    logical :: found
    integer :: stat
    if (status /= SPH_OK) return
    call check_length(loc, name, ncol, n, path, found, status, message)
    if (status /= SPH_OK) return
    if (.not. found) then
      call set_error(status, message, SPH_ERR_INPUT, trim(path)//': no dataset PartType0/'//name)
      return
    end if
    allocate (buf(ncol, rows(n, share)), stat=stat)
    if (stat /= 0) then
      call set_error(status, message, SPH_ERR_MEMORY, 'cannot allocate memory for '//name)
      return
    end if
    call read_dataset(loc, name, H5T_NATIVE_DOUBLE, c_loc(buf), path, status, message, share)
    if (status == SPH_OK) call move_alloc(buf, values)
  end subroutine read_vectors

  !> Rows a read keeps: n, or those of the share.
  pure integer function rows(n, share)
    integer, intent(in) :: n
    type(particle_range_t), intent(in), optional :: share
    rows = n
    if (present(share)) rows = share%count
  end function rows

  subroutine read_reals(loc, name, n, values, required, found, path, status, message, share)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name, path
    integer, intent(in) :: n
    real(dp), allocatable, intent(inout) :: values(:)
    logical, intent(in) :: required
    logical, intent(out) :: found
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    type(particle_range_t), intent(in), optional :: share
    real(dp), allocatable, target :: buf(:)
    integer :: stat
    found = .false.
    if (status /= SPH_OK) return
    call check_length(loc, name, 0, n, path, found, status, message)
    if (status /= SPH_OK) return
    if (.not. found) then
      if (required) call set_error(status, message, SPH_ERR_INPUT, trim(path)// &
                                   ': no dataset PartType0/'//name)
      return
    end if
    allocate (buf(rows(n, share)), stat=stat)
    if (stat /= 0) then
      call set_error(status, message, SPH_ERR_MEMORY, 'cannot allocate memory for '//name)
      return
    end if
    call read_dataset(loc, name, H5T_NATIVE_DOUBLE, c_loc(buf), path, status, message, share)
    if (status == SPH_OK) call move_alloc(buf, values)
  end subroutine read_reals

  subroutine read_ints(loc, name, n, values, found, path, status, message, share)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name, path
    integer, intent(in) :: n
    integer, allocatable, intent(inout) :: values(:)
    logical, intent(out) :: found
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    type(particle_range_t), intent(in), optional :: share
    integer(i4), allocatable, target :: buf(:)
    found = .false.
    if (status /= SPH_OK) return
    call check_length(loc, name, 0, n, path, found, status, message)
    if (status /= SPH_OK .or. .not. found) return
    allocate (buf(rows(n, share)))
    call read_dataset(loc, name, h5kind_to_type(i4, H5_INTEGER_KIND), c_loc(buf), path, &
                      status, message, share)
    if (status == SPH_OK) values = int(buf)
  end subroutine read_ints

  subroutine read_ids(loc, name, n, values, found, path, status, message, share)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name, path
    integer, intent(in) :: n
    integer(i8), allocatable, intent(inout) :: values(:)
    logical, intent(out) :: found
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    type(particle_range_t), intent(in), optional :: share
    integer(i8), allocatable, target :: buf(:)
    found = .false.
    if (status /= SPH_OK) return
    call check_length(loc, name, 0, n, path, found, status, message)
    if (status /= SPH_OK .or. .not. found) return
    allocate (buf(rows(n, share)))
    call read_dataset(loc, name, h5kind_to_type(i8, H5_INTEGER_KIND), c_loc(buf), path, &
                      status, message, share)
    if (status == SPH_OK) call move_alloc(buf, values)
  end subroutine read_ids

  !> Open attribute `name` of `loc` if it exists; nvalues = its size.
  subroutine open_attribute(loc, name, capacity, attr, nvalues, found, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    integer, intent(in) :: capacity
    integer(hid_t), intent(out) :: attr
    integer, intent(out) :: nvalues
    logical, intent(out) :: found
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer(hid_t) :: space
    integer(hsize_t) :: npoints
    integer :: err
    attr = -1
    nvalues = 0
    found = .false.
    if (status /= SPH_OK) return
    call h5aexists_f(loc, name, found, err)
    if (err < 0) found = .false.
    if (.not. found) return
    call h5aopen_f(loc, name, attr, err)
    if (err < 0) then
      call set_error(status, message, SPH_ERR_INPUT, 'cannot open attribute '//name)
      return
    end if
    npoints = 0
    call h5aget_space_f(attr, space, err)
    if (err >= 0) then
      call h5sget_simple_extent_npoints_f(space, npoints, err)
      call h5sclose_f(space, err)
    end if
    nvalues = int(npoints)
    if (nvalues < 1 .or. nvalues > capacity) then
      call h5aclose_f(attr, err)
      attr = -1
      call set_error(status, message, SPH_ERR_INPUT, 'attribute '//name// &
                     ' has an unexpected size')
    end if
  end subroutine open_attribute

  subroutine finish_attribute(attr, name, err_read, status, message)
    integer(hid_t), intent(in) :: attr
    character(len=*), intent(in) :: name
    integer, intent(in) :: err_read
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer :: err
    call h5aclose_f(attr, err)
    if (err_read < 0) call set_error(status, message, SPH_ERR_INPUT, &
                                     'cannot read attribute '//name//' (wrong type?)')
  end subroutine finish_attribute

  subroutine get_attribute_real(loc, name, values, nvalues, found, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    real(dp), intent(inout) :: values(:)
    integer, intent(out) :: nvalues
    logical, intent(out) :: found
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    real(dp), allocatable, target :: buf(:)
    integer(hid_t) :: attr
    type(c_ptr) :: address
    integer :: err
    call open_attribute(loc, name, size(values), attr, nvalues, found, status, message)
    if (status /= SPH_OK .or. .not. found) return
    allocate (buf(nvalues))
    address = c_loc(buf)
    call h5aread_f(attr, H5T_NATIVE_DOUBLE, address, err)
    call finish_attribute(attr, name, err, status, message)
    if (status == SPH_OK) values(1:nvalues) = buf
  end subroutine get_attribute_real

  subroutine get_attribute_int(loc, name, values, nvalues, found, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    integer, intent(inout) :: values(:)
    integer, intent(out) :: nvalues
    logical, intent(out) :: found
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer(i8), allocatable :: buf(:)
    allocate (buf(size(values)))
    buf = int(values, i8)
    call get_attribute_i8(loc, name, buf, nvalues, found, status, message)
    if (status == SPH_OK .and. found) then
      if (any(abs(buf(1:nvalues)) > int(huge(1), i8))) then
        call set_error(status, message, SPH_ERR_INPUT, 'attribute '//name// &
                       ' is out of range')
        return
      end if
      values(1:nvalues) = int(buf(1:nvalues))
    end if
  end subroutine get_attribute_int

  subroutine get_attribute_i8(loc, name, values, nvalues, found, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    integer(i8), intent(inout) :: values(:)
    integer, intent(out) :: nvalues
    logical, intent(out) :: found
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer(i8), allocatable, target :: buf(:)
    integer(hid_t) :: attr
    type(c_ptr) :: address
    integer :: err
    call open_attribute(loc, name, size(values), attr, nvalues, found, status, message)
    if (status /= SPH_OK .or. .not. found) return
    allocate (buf(nvalues))
    address = c_loc(buf)
    call h5aread_f(attr, h5kind_to_type(i8, H5_INTEGER_KIND), address, err)
    call finish_attribute(attr, name, err, status, message)
    if (status == SPH_OK) values(1:nvalues) = buf
  end subroutine get_attribute_i8

  !> A fixed-length string attribute (as put_text_attribute and h5py write
  !> them), without trailing blanks or NULs.
  subroutine get_attribute_text(loc, name, text, found, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    character(len=:), allocatable, intent(out) :: text
    logical, intent(out) :: found
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    character(kind=c_char), allocatable, target :: buf(:)
    integer(hid_t) :: attr, file_type, mem_type
    integer(size_t) :: length
    type(c_ptr) :: address
    integer :: nvalues, err, err_close, k
    call open_attribute(loc, name, 1, attr, nvalues, found, status, message)
    if (status /= SPH_OK .or. .not. found) return
    call h5aget_type_f(attr, file_type, err)
    if (err >= 0) then
      call h5tget_size_f(file_type, length, err)
      call h5tclose_f(file_type, err_close)
    end if
    if (err >= 0) call h5tcopy_f(H5T_FORTRAN_S1, mem_type, err)
    if (err >= 0) then
      allocate (buf(max(int(length), 1)))
      buf = ' '
      call h5tset_size_f(mem_type, int(size(buf), size_t), err)
      address = c_loc(buf)
      if (err >= 0) call h5aread_f(attr, mem_type, address, err)
      call h5tclose_f(mem_type, err_close)
    end if
    call finish_attribute(attr, name, err, status, message)
    if (status /= SPH_OK) return
    do k = 1, size(buf)
      if (buf(k) == c_null_char) buf(k) = ' '
    end do
    length = size(buf)
    do while (length > 0)
      if (buf(length) /= ' ') exit
      length = length - 1
    end do
    allocate (character(len=length) :: text)
    do k = 1, int(length)
      text(k:k) = buf(k)
    end do
  end subroutine get_attribute_text

  ! ---------------------------------------------------------------- writing

  !> Write a snapshot atomically: under a temporary name in the same
  !> directory, renamed to `path` only once it is complete and closed.
  !> Coordinates and Velocities are zero-padded to three columns; without
  !> `snap%ids` the ParticleIDs are 1..n.  `params` become attributes of
  !> `/Parameters`.
  subroutine write_snapshot(path, snap, params, status, message)
    character(len=*), intent(in) :: path
    type(snapshot_t), intent(in) :: snap
    type(snapshot_params_t), intent(in) :: params
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    type(snapshot_writer_t) :: writer
    call begin_snapshot(writer, path, snap, params, snap%n, status, message)
    if (status == SPH_OK) call end_snapshot(writer, status, message)
  end subroutine write_snapshot

  !> Start a snapshot of `total` gas particles under a temporary name: the
  !> header, parameters, sinks and restart data of `first`, and its gas as
  !> the first rows.  The other rows follow by add_snapshot_rows, in parts
  !> holding the same fields; end_snapshot gives the file its name.  On an
  !> error the temporary file is removed.
  subroutine begin_snapshot(writer, path, first, params, total, status, message)
    type(snapshot_writer_t), intent(out) :: writer
    character(len=*), intent(in) :: path
    type(snapshot_t), intent(in) :: first
    type(snapshot_params_t), intent(in) :: params
    integer, intent(in) :: total
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: err

    status = SPH_OK
    message = ''
    call check_snapshot(first, status, message, total)
    if (status /= SPH_OK) return
    if (len_trim(path) == 0 .or. len_trim(path) > PATH_LEN - 32) then
      call set_error(status, message, SPH_ERR_INPUT, 'invalid snapshot path')
      return
    end if
    call open_library(status, message)
    if (status /= SPH_OK) return
    writer%path = trim(path)
    writer%temporary = temporary_name(trim(path))
    writer%total = total
    writer%relativistic = first%relativistic
    writer%has_restart_data = first%has_restart_data
    writer%has_potential = allocated(first%potential)
    call h5fcreate_f(writer%temporary, H5F_ACC_TRUNC_F, writer%file_id, err)
    if (err < 0) then
      writer%file_id = -1
      call set_error(status, message, SPH_ERR_INPUT, 'cannot create '//writer%temporary// &
                     ' (does the directory of '//trim(path)//' exist and is it writable?)')
      return
    end if
    call write_contents(writer%file_id, first, params, total, status, message)
    writer%written = first%n
    if (status /= SPH_OK) call abandon(writer, status, message)
  end subroutine begin_snapshot

  !> The next part's gas rows (the fields begin_snapshot's part had).
  subroutine add_snapshot_rows(writer, part, status, message)
    type(snapshot_writer_t), intent(inout) :: writer
    type(snapshot_t), intent(in) :: part
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    if (.not. begun(writer, status, message)) return
    call check_snapshot(part, status, message, writer%total)
    if (status == SPH_OK .and. (part%relativistic .neqv. writer%relativistic .or. &
                                (part%has_restart_data .neqv. writer%has_restart_data) .or. &
                                (allocated(part%potential) .neqv. writer%has_potential))) &
      call set_error(status, message, SPH_ERR_INPUT, 'a part of the snapshot has other fields')
    if (status == SPH_OK .and. writer%written + part%n > writer%total) &
      call set_error(status, message, SPH_ERR_INPUT, 'more gas rows than the snapshot has')
    if (status == SPH_OK) &
      call write_gas(writer%file_id, part, particle_range_t(writer%written + 1, part%n, &
                                                            writer%total, .false.), &
                     status, message)
    writer%written = writer%written + part%n
    if (status /= SPH_OK) call abandon(writer, status, message)
  end subroutine add_snapshot_rows

  !> Close the snapshot and rename it to its path (all rows written).
  subroutine end_snapshot(writer, status, message)
    type(snapshot_writer_t), intent(inout) :: writer
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    integer :: err, res
    if (.not. begun(writer, status, message)) return
    if (writer%written /= writer%total) then
      call set_error(status, message, SPH_ERR_INPUT, 'fewer gas rows than the snapshot has')
      call abandon(writer, status, message)
      return
    end if
    call h5fclose_f(writer%file_id, err)
    writer%file_id = -1
    if (err < 0) call set_error(status, message, SPH_ERR_INPUT, 'cannot close '// &
                                writer%temporary)
    if (status == SPH_OK) then
      res = c_rename(writer%temporary//c_null_char, writer%path//c_null_char)
      if (res /= 0) call set_error(status, message, SPH_ERR_INPUT, &
                                   'cannot rename '//writer%temporary//' to '//writer%path)
    end if
    if (status /= SPH_OK) call abandon(writer, status, message)
  end subroutine end_snapshot

  !> Whether begin_snapshot opened the writer (status SPH_OK), else an error.
  logical function begun(writer, status, message)
    type(snapshot_writer_t), intent(in) :: writer
    integer, intent(out) :: status
    character(len=*), intent(out) :: message
    status = SPH_OK
    message = ''
    begun = writer%file_id >= 0
    if (.not. begun) call set_error(status, message, SPH_ERR_INPUT, 'no snapshot begun')
  end function begun

  !> After an error: close and remove the temporary file, and name the path
  !> in the message.
  subroutine abandon(writer, status, message)
    type(snapshot_writer_t), intent(inout) :: writer
    integer, intent(in) :: status
    character(len=*), intent(inout) :: message
    integer :: err, res
    if (status == SPH_OK) return
    if (writer%file_id >= 0) call h5fclose_f(writer%file_id, err)
    writer%file_id = -1
    res = c_remove(writer%temporary//c_null_char)
    if (index(message, writer%temporary) == 0) &
      message = 'writing '//writer%path//': '//trim(message)
  end subroutine abandon

  !> The arrays of a snapshot (or of one part of a snapshot of `total` gas
  !> particles) have the shapes its counts say.
  subroutine check_snapshot(snap, status, message, total)
    type(snapshot_t), intent(in) :: snap
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer, intent(in) :: total
    logical :: ok
    if (snap%ndim < 1 .or. snap%ndim > 3 .or. snap%n < 0 .or. total + snap%ns < 1) then
      call set_error(status, message, SPH_ERR_INPUT, &
                     'snapshot needs 1 <= ndim <= 3 and at least one particle or sink')
      return
    end if
    ok = allocated(snap%x) .and. allocated(snap%v) .and. allocated(snap%mass) .and. &
         allocated(snap%rho) .and. allocated(snap%u) .and. allocated(snap%h) .and. &
         allocated(snap%pressure) .and. allocated(snap%alpha) .and. allocated(snap%frozen)
    if (ok) ok = all(shape(snap%x) == [snap%ndim, snap%n]) .and. &
                 all(shape(snap%v) == [snap%ndim, snap%n]) .and. &
                 size(snap%mass) == snap%n .and. size(snap%rho) == snap%n .and. &
                 size(snap%u) == snap%n .and. size(snap%h) == snap%n .and. &
                 size(snap%pressure) == snap%n .and. size(snap%alpha) == snap%n .and. &
                 size(snap%frozen) == snap%n
    if (ok .and. allocated(snap%ids)) ok = size(snap%ids) == snap%n
    if (ok .and. snap%has_restart_data) then
      ok = allocated(snap%acc) .and. allocated(snap%dudt) .and. allocated(snap%divv) .and. &
           allocated(snap%omega) .and. allocated(snap%sound_speed) .and. allocated(snap%alpha_u)
      if (ok) ok = all(shape(snap%acc) == [snap%ndim, snap%n]) .and. &
                   size(snap%dudt) == snap%n .and. size(snap%divv) == snap%n .and. &
                   size(snap%omega) == snap%n .and. size(snap%sound_speed) == snap%n .and. &
                   size(snap%alpha_u) == snap%n
    end if
    if (ok .and. snap%relativistic) then
      ok = allocated(snap%momentum) .and. allocated(snap%energy)
      if (ok) ok = all(shape(snap%momentum) == [snap%ndim, snap%n]) .and. &
                   size(snap%energy) == snap%n
    end if
    if (.not. ok) call set_error(status, message, SPH_ERR_INPUT, &
                                 'snapshot arrays are missing or have the wrong shape')
  end subroutine check_snapshot

  !> Everything but the gas rows after the first part's (`total` gas
  !> particles in all).
  subroutine write_contents(file_id, snap, params, total, status, message)
    integer(hid_t), intent(in) :: file_id
    type(snapshot_t), intent(in) :: snap
    type(snapshot_params_t), intent(in) :: params
    integer, intent(in) :: total
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer(hid_t) :: group
    integer(i8) :: counts(6)
    integer :: err, k

    counts = 0
    counts(1) = total
    counts(6) = snap%ns

    call create_group(file_id, 'Header', group, status, message)
    call put_reals_attribute(group, 'BoxSize', snap%box_size, status, message)
    call put_u64_attribute(group, 'NumPart_ThisFile', counts, status, message)
    call put_u64_attribute(group, 'NumPart_Total', counts, status, message)
    call put_u64_attribute(group, 'NumPart_Total_HighWord', [(0_i8, k=1, 6)], status, message)
    call put_reals_attribute(group, 'MassTable', [(0.0_dp, k=1, 6)], status, message)
    call put_reals_attribute(group, 'Time', [snap%time], status, message)
    call put_reals_attribute(group, 'Redshift', [0.0_dp], status, message)
    call put_reals_attribute(group, 'Scale-factor', [1.0_dp], status, message)
    call put_i32_attribute(group, 'Dimension', [int(snap%ndim, i4)], status, message)
    call put_int_attribute(group, 'NumFilesPerSnapshot', 1, status, message)
    call put_int_attribute(group, 'Flag_Entropy_ICs', 0, status, message)
    call put_text_attribute(group, 'OutputType', 'FullVolume', status, message)
    if (group >= 0) call h5gclose_f(group, err)

    ! Code units (dimensionless problems): every base unit is 1 in cgs.
    call create_group(file_id, 'Units', group, status, message)
    call put_reals_attribute(group, 'Unit mass in cgs (U_M)', [1.0_dp], status, message)
    call put_reals_attribute(group, 'Unit length in cgs (U_L)', [1.0_dp], status, message)
    call put_reals_attribute(group, 'Unit time in cgs (U_t)', [1.0_dp], status, message)
    call put_reals_attribute(group, 'Unit current in cgs (U_I)', [1.0_dp], status, message)
    call put_reals_attribute(group, 'Unit temperature in cgs (U_T)', [1.0_dp], status, message)
    if (group >= 0) call h5gclose_f(group, err)
    call create_group(file_id, 'Cosmology', group, status, message)
    call put_i32_attribute(group, 'Cosmological run', [0_i4], status, message)
    if (group >= 0) call h5gclose_f(group, err)
    call create_group(file_id, 'Code', group, status, message)
    call put_text_attribute(group, 'Code', 'sphcore', status, message)
    if (group >= 0) call h5gclose_f(group, err)

    call create_group(file_id, 'Parameters', group, status, message)
    do k = 1, params%count
      associate (e => params%entries(k))
        select case (e%kind)
        case (PARAM_REAL)
          call put_real_attribute(group, e%name, e%reals(1), status, message)
        case (PARAM_REALS)
          call put_reals_attribute(group, e%name, e%reals, status, message)
        case (PARAM_INTEGER)
          call put_int_attribute(group, e%name, e%int_value, status, message)
        case (PARAM_TEXT)
          call put_text_attribute(group, e%name, e%text, status, message)
        end select
      end associate
    end do
    if (group >= 0) call h5gclose_f(group, err)

    call write_gas(file_id, snap, particle_range_t(1, snap%n, total), status, message)
    if (snap%ns > 0) call write_sinks()

    if (snap%has_restart_data) then
      call create_group(file_id, 'RestartData', group, status, message)
      call put_int8_attribute(group, 'Step', snap%restart%steps, status, message)
      call put_real_attribute(group, 'TimeStepCourant', snap%restart%dt_courant, status, message)
      call put_real_attribute(group, 'TimeStepForce', snap%restart%dt_force, status, message)
      call put_int8_attribute(group, 'NextOutputIndex', snap%restart%next_output, status, message)
      call put_int8_attribute(group, 'NextSnapshotNumber', snap%restart%next_snapshot, status, &
                              message)
      call put_real_attribute(group, 'InitialEnergy', snap%restart%initial_energy, status, &
                              message)
      if (allocated(snap%restart%signature)) &
        call put_text_attribute(group, 'RunSignature', snap%restart%signature, status, message)
      call put_real_attribute(group, 'TimeStepGravity', snap%restart%dt_gravity, status, message)
      call put_real_attribute(group, 'PotentialEnergy', snap%restart%potential_energy, status, &
                              message)
      if (any(snap%restart%absorbed /= 0.0_dp)) &
        call put_reals_attribute(group, 'AbsorbedTotals', snap%restart%absorbed, status, message)
      if (group >= 0) call h5gclose_f(group, err)
    end if

  contains

    !> PartType5: the sinks.
    subroutine write_sinks()
      real(dp), allocatable :: sink_padded(:, :)
      call create_group(file_id, 'PartType5', group, status, message)
      allocate (sink_padded(3, snap%ns))
      sink_padded = 0.0_dp
      sink_padded(1:snap%ndim, :) = snap%sink_x
      call put_reals_2d(group, 'Coordinates', sink_padded, [1.0_dp, 0.0_dp, 0.0_dp], &
                        'Positions of the sinks', status, message)
      sink_padded(1:snap%ndim, :) = snap%sink_v
      call put_reals_2d(group, 'Velocities', sink_padded, [1.0_dp, 0.0_dp, -1.0_dp], &
                        'Velocities of the sinks', status, message)
      sink_padded(1:snap%ndim, :) = snap%sink_acc
      call put_reals_2d(group, 'Acceleration', sink_padded, [1.0_dp, 0.0_dp, -2.0_dp], &
                        'Acceleration of the last force evaluation', status, message)
      call put_reals_2d(group, 'AngularMomenta', snap%sink_spin, [2.0_dp, 1.0_dp, -1.0_dp], &
                        'Spin angular momentum (accreted orbital angular momentum)', status, &
                        message)
      call put_reals_2d(group, 'PendingTorques', snap%sink_torque, [2.0_dp, 1.0_dp, -2.0_dp], &
                        'Couple of the last accretions, applied to the spin at the next kick', &
                        status, message)
      call put_reals_1d(group, 'Masses', snap%sink_mass, [0.0_dp, 1.0_dp, 0.0_dp], &
                        'Masses of the sinks', status, message)
      call put_reals_1d(group, 'AccretionRadii', snap%sink_radius, [1.0_dp, 0.0_dp, 0.0_dp], &
                        'Accretion radius (0: no accretion)', status, message)
      call put_reals_1d(group, 'Softenings', snap%sink_softening, [1.0_dp, 0.0_dp, 0.0_dp], &
                        'Softening length of the kernel-softened potential (0: Newtonian)', &
                        status, message)
      call put_reals_1d(group, 'Potentials', snap%sink_potential, [2.0_dp, 0.0_dp, -2.0_dp], &
                        'Gravitational potential per unit mass', status, message)
      call put_u64_1d(group, 'ParticleIDs', snap%sink_ids, status, message)
      if (group >= 0) call h5gclose_f(group, err)
    end subroutine write_sinks
  end subroutine write_contents

  !> The gas rows of `snap` as rows rows%first .. of the PartType0 datasets
  !> (created, with their attributes, for the first rows).
  subroutine write_gas(file_id, snap, rows, status, message)
    integer(hid_t), intent(in) :: file_id
    type(snapshot_t), intent(in) :: snap
    type(particle_range_t), intent(in) :: rows
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer(hid_t) :: group
    real(dp), allocatable :: padded(:, :)
    integer(i8), allocatable :: ids(:)
    real(dp) :: d
    integer :: err, a

    d = real(snap%ndim, dp)
    ! Unit exponents (length, mass, time) in D dimensions: a density is
    ! mass per length^D, a pressure energy per length^D.
    if (rows%creates) then
      call create_group(file_id, 'PartType0', group, status, message)
    else
      call open_group(file_id, 'PartType0', group, '', status, message)
    end if
    allocate (padded(3, snap%n))
    padded = 0.0_dp
    padded(1:snap%ndim, :) = snap%x
    call put_reals_2d(group, 'Coordinates', padded, [1.0_dp, 0.0_dp, 0.0_dp], &
                      'Positions of the particles', status, message, rows)
    padded(1:snap%ndim, :) = snap%v
    call put_reals_2d(group, 'Velocities', padded, [1.0_dp, 0.0_dp, -1.0_dp], &
                      'Velocities of the particles', status, message, rows)
    call put_reals_1d(group, 'Masses', snap%mass, [0.0_dp, 1.0_dp, 0.0_dp], &
                      'Masses of the particles', status, message, rows)
    call put_reals_1d(group, 'Density', snap%rho, [-d, 1.0_dp, 0.0_dp], &
                      'SPH density', status, message, rows)
    call put_reals_1d(group, 'InternalEnergy', snap%u, [2.0_dp, 0.0_dp, -2.0_dp], &
                      'Specific internal energy', status, message, rows)
    call put_reals_1d(group, 'SmoothingLength', snap%h, [1.0_dp, 0.0_dp, 0.0_dp], &
                      'Smoothing length h (kernel support R h)', status, message, rows)
    call put_reals_1d(group, 'Pressure', snap%pressure, [2.0_dp - d, 1.0_dp, -2.0_dp], &
                      'Pressure', status, message, rows)
    call put_reals_1d(group, 'ViscosityAlpha', snap%alpha, [0.0_dp, 0.0_dp, 0.0_dp], &
                      'Artificial viscosity coefficient alpha', status, message, rows)
    if (allocated(snap%ids)) then
      ids = snap%ids
    else
      ids = [(int(rows%first - 1 + a, i8), a=1, snap%n)]
    end if
    call put_u64_1d(group, 'ParticleIDs', ids, status, message, rows)
    call put_i32_1d(group, 'IsBoundary', int(snap%frozen, i4), status, message, rows)
    if (allocated(snap%potential)) &
      call put_reals_1d(group, 'Potentials', snap%potential, [2.0_dp, 0.0_dp, -2.0_dp], &
                        'Gravitational potential per unit mass', status, message, rows)
    if (snap%has_restart_data) then
      padded(1:snap%ndim, :) = snap%acc
      call put_reals_2d(group, 'Acceleration', padded, [1.0_dp, 0.0_dp, -2.0_dp], &
                        'Acceleration of the last force evaluation', status, message, rows)
      call put_reals_1d(group, 'InternalEnergyRate', snap%dudt, [2.0_dp, 0.0_dp, -3.0_dp], &
                        'du/dt of the last force evaluation', status, message, rows)
      call put_reals_1d(group, 'VelocityDivergence', snap%divv, [0.0_dp, 0.0_dp, -1.0_dp], &
                        'SPH velocity divergence of the last evaluation', status, message, &
                        rows)
      call put_reals_1d(group, 'GradHTerm', snap%omega, [0.0_dp, 0.0_dp, 0.0_dp], &
                        'Omega, the grad-h correction factor', status, message, rows)
      call put_reals_1d(group, 'SoundSpeed', snap%sound_speed, [1.0_dp, 0.0_dp, -1.0_dp], &
                        'Sound speed', status, message, rows)
      call put_reals_1d(group, 'ConductivityAlpha', snap%alpha_u, [0.0_dp, 0.0_dp, 0.0_dp], &
                        'Artificial conductivity coefficient alpha_u', status, message, rows)
    end if
    if (snap%relativistic) then
      ! Per baryon in units of m0 c (momentum) and m0 c^2 (energy), c = 1.
      padded(1:snap%ndim, :) = snap%momentum
      call put_reals_2d(group, 'CanonicalMomentum', padded, [1.0_dp, 0.0_dp, -1.0_dp], &
                        'Canonical momentum per baryon S = Lorentz factor w v '// &
                        '(special-relativistic)', status, message, rows)
      call put_reals_1d(group, 'CanonicalEnergy', snap%energy, [2.0_dp, 0.0_dp, -2.0_dp], &
                        'Canonical energy per baryon epsilon = v.S + (1 + u)/Lorentz factor '// &
                        '(special-relativistic)', status, message, rows)
    end if
    if (group >= 0) call h5gclose_f(group, err)
  end subroutine write_gas

  subroutine create_group(loc, name, group, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    integer(hid_t), intent(out) :: group
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer :: err
    group = -1
    if (status /= SPH_OK) return
    call h5gcreate_f(loc, name, group, err)
    if (err < 0) then
      group = -1
      call set_error(status, message, SPH_ERR_INPUT, 'cannot create group /'//name)
    end if
  end subroutine create_group

  !> Create attribute `name` (scalar when count == 0) and write it.
  subroutine put_attribute(loc, name, file_type, mem_type, count, buf, status, message)
    integer(hid_t), intent(in) :: loc, file_type, mem_type
    character(len=*), intent(in) :: name
    integer, intent(in) :: count
    type(c_ptr), intent(in) :: buf
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer(hid_t) :: space, attr
    integer(hsize_t) :: dims(1)
    integer :: err, err_close
    if (status /= SPH_OK) return
    if (count == 0) then
      call h5screate_f(H5S_SCALAR_F, space, err)
    else
      dims(1) = count
      call h5screate_simple_f(1, dims, space, err)
    end if
    if (err >= 0) then
      call h5acreate_f(loc, name, file_type, space, attr, err)
      if (err >= 0) then
        call h5awrite_f(attr, mem_type, buf, err)
        call h5aclose_f(attr, err_close)
        if (err_close < 0) err = err_close
      end if
      call h5sclose_f(space, err_close)
    end if
    if (err < 0) call set_error(status, message, SPH_ERR_INPUT, &
                                'cannot write attribute '//name)
  end subroutine put_attribute

  subroutine put_real_attribute(loc, name, value, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    real(dp), intent(in) :: value
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    real(dp), target :: buf
    buf = value
    call put_attribute(loc, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 0, c_loc(buf), status, &
                       message)
  end subroutine put_real_attribute

  subroutine put_reals_attribute(loc, name, values, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    real(dp), intent(in) :: values(:)
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    real(dp), allocatable, target :: buf(:)
    allocate (buf, source=values)
    call put_attribute(loc, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, size(buf), c_loc(buf), &
                       status, message)
  end subroutine put_reals_attribute

  subroutine put_int_attribute(loc, name, value, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    integer, intent(in) :: value
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer(i8), target :: buf
    buf = value
    call put_attribute(loc, name, H5T_STD_I64LE, h5kind_to_type(i8, H5_INTEGER_KIND), 0, &
                       c_loc(buf), status, message)
  end subroutine put_int_attribute

  subroutine put_int8_attribute(loc, name, value, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    integer(i8), intent(in) :: value
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer(i8), target :: buf
    buf = value
    call put_attribute(loc, name, H5T_STD_I64LE, h5kind_to_type(i8, H5_INTEGER_KIND), 0, &
                       c_loc(buf), status, message)
  end subroutine put_int8_attribute

  subroutine put_i32_attribute(loc, name, values, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    integer(i4), intent(in) :: values(:)
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer(i4), allocatable, target :: buf(:)
    allocate (buf, source=values)
    call put_attribute(loc, name, H5T_STD_I32LE, h5kind_to_type(i4, H5_INTEGER_KIND), &
                       size(buf), c_loc(buf), status, message)
  end subroutine put_i32_attribute

  subroutine put_u64_attribute(loc, name, values, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    integer(i8), intent(in) :: values(:)
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer(i8), allocatable, target :: buf(:)
    allocate (buf, source=values)
    call put_attribute(loc, name, H5T_STD_U64LE, h5kind_to_type(i8, H5_INTEGER_KIND), &
                       size(buf), c_loc(buf), status, message)
  end subroutine put_u64_attribute

  !> A fixed-length, null-terminated ASCII string attribute.
  subroutine put_text_attribute(loc, name, text, status, message)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name, text
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    character(kind=c_char), allocatable, target :: buf(:)
    integer(hid_t) :: string_type
    integer :: err, k, length
    if (status /= SPH_OK) return
    length = max(len(text), 1)
    allocate (buf(length))
    buf = ' '
    do k = 1, len(text)
      buf(k) = text(k:k)
    end do
    call h5tcopy_f(H5T_FORTRAN_S1, string_type, err)
    if (err >= 0) call h5tset_size_f(string_type, int(length, size_t), err)
    if (err >= 0) call h5tset_strpad_f(string_type, H5T_STR_NULLTERM_F, err)
    if (err < 0) then
      call set_error(status, message, SPH_ERR_INPUT, 'cannot make a string type for '//name)
      return
    end if
    call put_attribute(loc, name, string_type, string_type, 0, c_loc(buf), status, message)
    call h5tclose_f(string_type, err)
  end subroutine put_text_attribute

  !> Create dataset `name` with Fortran-order dims and write it, with
  !> SWIFT's unit attributes when `units` (exponents of length, mass and
  !> time) is given.
  !> Dataset `name` of the values at buf (shape dims) with its unit and
  !> description attributes.  With `rows`, the values are the rows
  !> rows%first .. (the last axis) of a dataset of rows%total rows: the first
  !> part creates it (and its attributes), a later part writes into it.
  subroutine put_dataset(loc, name, file_type, mem_type, dims, buf, status, message, units, &
                         description, rows)
    integer(hid_t), intent(in) :: loc, file_type, mem_type
    character(len=*), intent(in) :: name
    integer(hsize_t), intent(in) :: dims(:)
    type(c_ptr), intent(in) :: buf
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    real(dp), intent(in), optional :: units(3)
    character(len=*), intent(in), optional :: description
    type(particle_range_t), intent(in), optional :: rows
    integer(hid_t) :: space, dset
    integer(hsize_t) :: file_dims(size(dims)), offset(size(dims))
    integer :: err, err_close, last
    real(dp) :: exponents(3)
    logical :: create
    if (status /= SPH_OK) return
    exponents = 0.0_dp
    if (present(units)) exponents = units
    last = size(dims)
    file_dims = dims
    offset = 0
    create = .true.
    if (present(rows)) then
      file_dims(last) = int(rows%total, hsize_t)
      offset(last) = int(rows%first - 1, hsize_t)
      create = rows%creates
    end if
    if (create) then
      call h5screate_simple_f(size(file_dims), file_dims, space, err)
      if (err >= 0) then
        call h5dcreate_f(loc, name, file_type, space, dset, err)
        call h5sclose_f(space, err_close)
      end if
    else
      call h5dopen_f(loc, name, dset, err)
    end if
    if (err >= 0) then
      call write_rows(dset, mem_type, dims, file_dims, offset, buf, err)
      if (err >= 0 .and. create) call put_unit_attributes(dset, exponents, status, message)
      if (err >= 0 .and. create .and. present(description)) &
        call put_text_attribute(dset, 'Description', description, status, message)
      call h5dclose_f(dset, err_close)
      if (err_close < 0) err = err_close
    end if
    if (err < 0) call set_error(status, message, SPH_ERR_INPUT, &
                                'cannot write dataset PartType0/'//name)
  end subroutine put_dataset

  !> The values at buf (shape dims) into the open dataset (shape file_dims)
  !> at offset: the whole dataset, a hyperslab of it, or nothing for no rows.
  subroutine write_rows(dset, mem_type, dims, file_dims, offset, buf, err)
    integer(hid_t), intent(in) :: dset, mem_type
    integer(hsize_t), intent(in) :: dims(:), file_dims(:), offset(:)
    type(c_ptr), intent(in) :: buf
    integer, intent(out) :: err
    integer(hid_t) :: file_space, memory_space
    integer :: err_close
    err = 0
    if (any(dims == 0)) return
    if (all(dims == file_dims)) then
      call h5dwrite_f(dset, mem_type, buf, err)
      return
    end if
    call h5dget_space_f(dset, file_space, err)
    if (err < 0) return
    call h5sselect_hyperslab_f(file_space, H5S_SELECT_SET_F, offset, dims, err)
    if (err >= 0) call h5screate_simple_f(size(dims), dims, memory_space, err)
    if (err >= 0) then
      call h5dwrite_f(dset, mem_type, buf, err, memory_space, file_space)
      call h5sclose_f(memory_space, err_close)
    end if
    call h5sclose_f(file_space, err_close)
  end subroutine write_rows

  !> The attributes by which SWIFT (and swiftsimio) give a field its unit:
  !> the exponents of the base units and the conversion to cgs (1 here).
  subroutine put_unit_attributes(dset, exponents, status, message)
    integer(hid_t), intent(in) :: dset
    real(dp), intent(in) :: exponents(3)
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    call put_reals_attribute(dset, 'U_L exponent', [exponents(1)], status, message)
    call put_reals_attribute(dset, 'U_M exponent', [exponents(2)], status, message)
    call put_reals_attribute(dset, 'U_t exponent', [exponents(3)], status, message)
    call put_reals_attribute(dset, 'U_I exponent', [0.0_dp], status, message)
    call put_reals_attribute(dset, 'U_T exponent', [0.0_dp], status, message)
    call put_reals_attribute(dset, 'a-scale exponent', [0.0_dp], status, message)
    call put_reals_attribute(dset, 'h-scale exponent', [0.0_dp], status, message)
    call put_reals_attribute(dset, &
      'Conversion factor to CGS (not including cosmological corrections)', [1.0_dp], &
      status, message)
    call put_reals_attribute(dset, &
      'Conversion factor to physical CGS (including cosmological corrections)', [1.0_dp], &
      status, message)
  end subroutine put_unit_attributes

  subroutine put_reals_1d(loc, name, values, units, description, status, message, rows)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name, description
    real(dp), intent(in), target, contiguous :: values(:)
    real(dp), intent(in) :: units(3)
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    type(particle_range_t), intent(in), optional :: rows
    call put_dataset(loc, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &
                     [int(size(values), hsize_t)], c_loc(values), status, message, units, &
                     description, rows)
  end subroutine put_reals_1d

  subroutine put_reals_2d(loc, name, values, units, description, status, message, rows)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name, description
    real(dp), intent(in), target, contiguous :: values(:, :)
    real(dp), intent(in) :: units(3)
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    type(particle_range_t), intent(in), optional :: rows
    call put_dataset(loc, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &
                     int(shape(values), hsize_t), c_loc(values), status, message, units, &
                     description, rows)
  end subroutine put_reals_2d

  subroutine put_u64_1d(loc, name, values, status, message, rows)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    integer(i8), intent(in), target, contiguous :: values(:)
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    type(particle_range_t), intent(in), optional :: rows
    call put_dataset(loc, name, H5T_STD_U64LE, h5kind_to_type(i8, H5_INTEGER_KIND), &
                     [int(size(values), hsize_t)], c_loc(values), status, message, &
                     description='Unique particle identifiers', rows=rows)
  end subroutine put_u64_1d

  subroutine put_i32_1d(loc, name, values, status, message, rows)
    integer(hid_t), intent(in) :: loc
    character(len=*), intent(in) :: name
    integer(i4), intent(in), target, contiguous :: values(:)
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    type(particle_range_t), intent(in), optional :: rows
    call put_dataset(loc, name, H5T_STD_I32LE, h5kind_to_type(i4, H5_INTEGER_KIND), &
                     [int(size(values), hsize_t)], c_loc(values), status, message, &
                     description='1 for frozen boundary particles, 0 for gas', rows=rows)
  end subroutine put_i32_1d

  !> `dir/.name.tmpPID` for `dir/name`, as sphbench/snapshot.py names it.
  function temporary_name(path) result(temporary)
    character(len=*), intent(in) :: path
    character(len=:), allocatable :: temporary
    character(len=24) :: pid
    integer :: slash
    write (pid, '(i0)') c_getpid()
    slash = index(path, '/', back=.true.)
    temporary = path(1:slash)//'.'//path(slash + 1:)//'.tmp'//trim(pid)
  end function temporary_name

  ! ---------------------------------------------------------------- parameters

  subroutine param_append(list, name, entry)
    type(snapshot_params_t), intent(inout) :: list
    character(len=*), intent(in) :: name
    type(param_entry_t), intent(inout) :: entry
    type(param_entry_t), allocatable :: grown(:)
    if (.not. allocated(list%entries)) allocate (list%entries(16))
    if (list%count == size(list%entries)) then
      allocate (grown(2*size(list%entries)))
      grown(1:list%count) = list%entries(1:list%count)
      call move_alloc(grown, list%entries)
    end if
    entry%name = trim(name)
    list%count = list%count + 1
    list%entries(list%count) = entry
  end subroutine param_append

  !> Add a real parameter.
  subroutine param_add_real(list, name, value)
    type(snapshot_params_t), intent(inout) :: list
    character(len=*), intent(in) :: name
    real(dp), intent(in) :: value
    type(param_entry_t) :: entry
    entry%kind = PARAM_REAL
    entry%reals = [value]
    call param_append(list, name, entry)
  end subroutine param_add_real

  !> Add a vector of reals (a float64 array attribute).
  subroutine param_add_reals(list, name, values)
    type(snapshot_params_t), intent(inout) :: list
    character(len=*), intent(in) :: name
    real(dp), intent(in) :: values(:)
    type(param_entry_t) :: entry
    entry%kind = PARAM_REALS
    entry%reals = values
    call param_append(list, name, entry)
  end subroutine param_add_reals

  !> Add an integer parameter.
  subroutine param_add_integer(list, name, value)
    type(snapshot_params_t), intent(inout) :: list
    character(len=*), intent(in) :: name
    integer, intent(in) :: value
    type(param_entry_t) :: entry
    entry%kind = PARAM_INTEGER
    entry%int_value = value
    call param_append(list, name, entry)
  end subroutine param_add_integer

  !> Add a text parameter (trailing blanks are dropped).
  subroutine param_add_text(list, name, value)
    type(snapshot_params_t), intent(inout) :: list
    character(len=*), intent(in) :: name, value
    type(param_entry_t) :: entry
    entry%kind = PARAM_TEXT
    entry%text = trim(value)
    call param_append(list, name, entry)
  end subroutine param_add_text

  ! ---------------------------------------------------------------- library

  subroutine open_library(status, message)
    integer, intent(inout) :: status
    character(len=*), intent(inout) :: message
    integer :: err
    if (library_open) return
    call h5open_f(err)
    if (err < 0) then
      call set_error(status, message, SPH_ERR_INPUT, 'cannot initialise the HDF5 library')
      return
    end if
    ! Errors are reported through the status, not printed by the library.
    call h5eset_auto_f(0, err)
    library_open = .true.
  end subroutine open_library
end module sph_io_hdf5
