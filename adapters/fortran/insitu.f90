! insitu.f90 -- `use insitu`: the whole public C API of insitu (insitu.h) for Fortran 2008,
! through ISO_C_BINDING.
!
! How to use:
!   use insitu
!   type(c_ptr) :: vis
!   real(c_double), allocatable, target :: rho(:,:,:)     ! rho(nx, ny, nz), x fastest
!   real(c_double), allocatable, target :: px(:), py(:), pz(:)
!   if (insitu_create(vis, params_path="insitu.ini") /= INSITU_OK) &
!       print *, "no pictures: ", insitu_last_error()        ! the run goes on
!   do step = 1, nsteps
!       call advance(...)
!       ierr = insitu_set_grid(vis, rho, origin=[x0,y0,z0], spacing=[dx,dy,dz], name="density")
!       ierr = insitu_set_particles(vis, px, py, pz, constant_radius=h)
!       ierr = insitu_step(vis, step, t)                     ! renders when the step is due
!   end do
!   call insitu_destroy(vis)
!
! Handles: a context is a type(c_ptr); c_null_ptr (what a failed insitu_create leaves) is
! accepted by every call, which then returns INSITU_ERR_INVALID_ARGUMENT and does nothing.
!
! Array order: a Fortran grid array v(nx, ny, nz) is stored first index fastest, which is
! insitu's order (value (i,j,k) = values[i + nx*(j + ny*k)], x fastest): pass it as it is, no
! transpose. Fortran index (i, j, k) is the cell centred at origin + (i-1, j-1, k-1) * spacing.
! Interleaved particle positions are pos(3, n) (pos(:, i) = x, y, z of particle i).
!
! Borrowing: as in C, every array handed over (grid values, positions, radii, ids, attribute
! values, and the insitu_attribute_f objects themselves, whose names insitu reads at the step)
! must stay allocated, unmoved and unchanged until the next insitu_step returns. That is why
! the dummy arguments are `contiguous, target`: pass whole arrays (or contiguous sections) that
! have the TARGET attribute, not expressions or temporaries.
!
! Strings: Fortran strings in, trailing blanks kept as the caller wrote them (trim() them if
! needed); the module adds the terminating NUL. Strings out (insitu_last_error,
! insitu_result_string, insitu_version) are allocatable character, copied from C.
!
! Everything of insitu.h is here: the result, dtype and log-level constants, the C structs
! as bind(C) types (insitu_desc_c, insitu_grid_c, insitu_particles_c, insitu_attribute_c,
! insitu_step_stats_c) and interfaces to the C functions under the names insitu_c_*, for codes
! that want the C API as it is (strides, ids, a log callback through c_funloc); and convenience
! wrappers with Fortran arrays and strings under the C names.
module insitu
    use, intrinsic :: iso_c_binding
    implicit none
    private

    ! the kinds and handle type a caller needs without its own `use iso_c_binding`
    public :: c_ptr, c_null_ptr, c_associated, c_double, c_float, c_int, c_int64_t, c_size_t, &
        c_funptr, c_funloc, c_null_funptr

    ! insitu_result: the values are part of the ABI
    integer(c_int), parameter, public :: INSITU_OK = 0, INSITU_ERR_INVALID_ARGUMENT = 1, &
        INSITU_ERR_OUT_OF_MEMORY = 2, INSITU_ERR_PARAMS = 3, INSITU_ERR_IO = 4, &
        INSITU_ERR_NO_DISPLAY = 5, INSITU_ERR_GL = 6, INSITU_ERR_CALL_ORDER = 7, &
        INSITU_ERR_EXR = 8, INSITU_ERR_COLORMAP = 9, INSITU_ERR_DISABLED = 10, &
        INSITU_ERR_OVERFLOW = 11, INSITU_ERR_INTERNAL = 12
    ! insitu_dtype
    integer(c_int), parameter, public :: INSITU_FLOAT32 = 1, INSITU_FLOAT64 = 2
    ! insitu_log_level
    integer(c_int), parameter, public :: INSITU_LOG_ERROR = 0, INSITU_LOG_WARNING = 1, &
        INSITU_LOG_INFO = 2, INSITU_LOG_DEBUG = 3

    ! The C structs of insitu.h, field for field.
    type, bind(c), public :: insitu_desc_c
        type(c_ptr) :: params_path = c_null_ptr
        type(c_ptr) :: params_text = c_null_ptr
        type(c_ptr) :: params_name = c_null_ptr
        type(c_funptr) :: log = c_null_funptr    ! subroutine(user, level, message) bind(c)
        type(c_ptr) :: log_user = c_null_ptr
        integer(c_int) :: log_level = 0
        type(c_ptr) :: params_dir = c_null_ptr    ! folder for params_text's relative paths
    end type

    type, bind(c), public :: insitu_grid_c
        integer(c_int64_t) :: dims(3) = 0
        real(c_double) :: origin(3) = 0
        real(c_double) :: spacing(3) = 0
        integer(c_int) :: dtype = 0
        type(c_ptr) :: values = c_null_ptr
        type(c_ptr) :: name = c_null_ptr
    end type

    type, bind(c), public :: insitu_attribute_c
        type(c_ptr) :: name = c_null_ptr
        integer(c_int) :: dtype = 0
        type(c_ptr) :: values = c_null_ptr
        integer(c_size_t) :: stride = 0
    end type

    type, bind(c), public :: insitu_particles_c
        integer(c_size_t) :: count = 0
        integer(c_int) :: position_dtype = 0
        type(c_ptr) :: x = c_null_ptr, y = c_null_ptr, z = c_null_ptr
        type(c_ptr) :: xyz = c_null_ptr
        integer(c_size_t) :: stride = 0
        integer(c_int) :: radius_dtype = 0
        type(c_ptr) :: radius = c_null_ptr
        integer(c_size_t) :: radius_stride = 0
        real(c_double) :: constant_radius = 0
        type(c_ptr) :: ids = c_null_ptr
        integer(c_size_t) :: attribute_count = 0
        type(c_ptr) :: attributes = c_null_ptr
    end type

    type, bind(c), public :: insitu_step_stats_c
        integer(c_int64_t) :: step = -1
        integer(c_int) :: frames_written = 0
        integer(c_int64_t) :: grid_invalid = 0     ! uint64_t in C
        real(c_double) :: grid_range(2) = 0
        real(c_double) :: upload_ms = 0, render_ms = 0, write_ms = 0
    end type

    ! A named particle attribute for insitu_set_particles (made by insitu_attribute()): it
    ! holds the NUL-terminated name insitu reads at the step, so it must live (TARGET) until
    ! insitu_step returns, like the values it points to.
    type, public :: insitu_attribute_f
        character(kind=c_char) :: cname(128) = c_null_char
        integer(c_int) :: dtype = 0
        type(c_ptr) :: values = c_null_ptr
    end type

    ! ---------------------------------------------------------------- the C functions
    interface
        function insitu_c_create(desc, out) bind(c, name="insitu_create") result(r)
            import :: c_int, c_ptr, insitu_desc_c
            type(insitu_desc_c), intent(in) :: desc
            type(c_ptr), intent(out) :: out
            integer(c_int) :: r
        end function
        subroutine insitu_c_destroy(ctx) bind(c, name="insitu_destroy")
            import :: c_ptr
            type(c_ptr), intent(inout) :: ctx
        end subroutine
        function insitu_c_last_error(ctx) bind(c, name="insitu_last_error") result(s)
            import :: c_ptr
            type(c_ptr), value :: ctx
            type(c_ptr) :: s
        end function
        function insitu_c_result_string(res) bind(c, name="insitu_result_string") result(s)
            import :: c_ptr, c_int
            integer(c_int), value :: res
            type(c_ptr) :: s
        end function
        function insitu_c_version() bind(c, name="insitu_version") result(s)
            import :: c_ptr
            type(c_ptr) :: s
        end function
        subroutine insitu_c_version_numbers(major, minor, patch) bind(c, name="insitu_version_numbers")
            import :: c_int
            integer(c_int), intent(out) :: major, minor, patch
        end subroutine
        function insitu_c_set_grid(ctx, grid) bind(c, name="insitu_set_grid") result(r)
            import :: c_ptr, c_int, insitu_grid_c
            type(c_ptr), value :: ctx
            type(insitu_grid_c), intent(in) :: grid
            integer(c_int) :: r
        end function
        function insitu_c_set_particles(ctx, particles) bind(c, name="insitu_set_particles") result(r)
            import :: c_ptr, c_int, insitu_particles_c
            type(c_ptr), value :: ctx
            type(insitu_particles_c), intent(in) :: particles
            integer(c_int) :: r
        end function
        function insitu_c_step(ctx, step, time) bind(c, name="insitu_step") result(r)
            import :: c_ptr, c_int, c_int64_t, c_double
            type(c_ptr), value :: ctx
            integer(c_int64_t), value :: step
            real(c_double), value :: time
            integer(c_int) :: r
        end function
        function insitu_c_get_step_stats(ctx, out) bind(c, name="insitu_get_step_stats") result(r)
            import :: c_ptr, c_int, insitu_step_stats_c
            type(c_ptr), value :: ctx
            type(insitu_step_stats_c), intent(out) :: out
            integer(c_int) :: r
        end function
        function c_strlen(s) bind(c, name="strlen") result(n)
            import :: c_ptr, c_size_t
            type(c_ptr), value :: s
            integer(c_size_t) :: n
        end function
    end interface

    public :: insitu_c_create, insitu_c_destroy, insitu_c_last_error, insitu_c_result_string, &
        insitu_c_version, insitu_c_version_numbers, insitu_c_set_grid, insitu_c_set_particles, &
        insitu_c_step, insitu_c_get_step_stats

    ! ---------------------------------------------------------------- Fortran wrappers
    public :: insitu_create, insitu_destroy, insitu_last_error, insitu_result_string, &
        insitu_version, insitu_version_numbers, insitu_set_grid, insitu_set_particles, &
        insitu_set_particles_xyz, insitu_step, insitu_get_step_stats, insitu_attribute

    interface insitu_set_grid
        module procedure set_grid_r8, set_grid_r4
    end interface
    interface insitu_set_particles
        module procedure set_particles_r8, set_particles_r4
    end interface
    interface insitu_set_particles_xyz
        module procedure set_particles_xyz_r8, set_particles_xyz_r4
    end interface
    interface insitu_step
        module procedure step_i8, step_i4
    end interface
    interface insitu_attribute
        module procedure attribute_r8, attribute_r4
    end interface

    ! The grid's name is read during insitu_set_grid only, but insitu.h calls it borrowed
    ! until the step: keep the last one here.
    character(kind=c_char), target, save :: grid_name_buf(256) = c_null_char

contains

    ! A Fortran string as a NUL-terminated C string (into an allocatable buffer).
    subroutine to_c(s, buf)
        character(len=*), intent(in) :: s
        character(kind=c_char), allocatable, target, intent(out) :: buf(:)
        integer :: i
        allocate(buf(len(s) + 1))
        do i = 1, len(s)
            buf(i) = s(i:i)
        end do
        buf(len(s) + 1) = c_null_char
    end subroutine

    ! A C string (NULL: "") as an allocatable Fortran string.
    function from_c(p) result(s)
        type(c_ptr), intent(in) :: p
        character(len=:), allocatable :: s
        character(kind=c_char), pointer :: chars(:)
        integer :: n, i
        if (.not. c_associated(p)) then
            s = ""
            return
        end if
        n = int(c_strlen(p))
        call c_f_pointer(p, chars, [n])
        allocate(character(len=n) :: s)
        do i = 1, n
            s(i:i) = chars(i)
        end do
    end function

    ! insitu_create: exactly one of params_path and params_text. log/log_user/log_level as in
    ! insitu_desc (log: c_funloc of a bind(c) subroutine(user, level, message), with
    ! type(c_ptr), value :: user; integer(c_int), value :: level; type(c_ptr), value :: message).
    ! On failure ctx is c_null_ptr and insitu_last_error() says why.
    function insitu_create(ctx, params_path, params_text, params_name, log, log_user, log_level) result(r)
        type(c_ptr), intent(out) :: ctx
        character(len=*), intent(in), optional :: params_path, params_text, params_name
        type(c_funptr), intent(in), optional :: log
        type(c_ptr), intent(in), optional :: log_user
        integer(c_int), intent(in), optional :: log_level
        integer(c_int) :: r
        type(insitu_desc_c) :: d
        character(kind=c_char), allocatable, target :: path(:), text(:), name(:)
        if (present(params_path)) then
            call to_c(params_path, path)
            d%params_path = c_loc(path)
        end if
        if (present(params_text)) then
            call to_c(params_text, text)
            d%params_text = c_loc(text)
        end if
        if (present(params_name)) then
            call to_c(params_name, name)
            d%params_name = c_loc(name)
        end if
        if (present(log)) d%log = log
        if (present(log_user)) d%log_user = log_user
        if (present(log_level)) d%log_level = log_level
        r = insitu_c_create(d, ctx)
    end function

    ! Frees the context and sets ctx to c_null_ptr; accepts c_null_ptr.
    subroutine insitu_destroy(ctx)
        type(c_ptr), intent(inout) :: ctx
        call insitu_c_destroy(ctx)
    end subroutine

    ! The context's last error; without ctx (or c_null_ptr) the last failed insitu_create's.
    function insitu_last_error(ctx) result(s)
        type(c_ptr), intent(in), optional :: ctx
        character(len=:), allocatable :: s
        if (present(ctx)) then
            s = from_c(insitu_c_last_error(ctx))
        else
            s = from_c(insitu_c_last_error(c_null_ptr))
        end if
    end function

    function insitu_result_string(res) result(s)
        integer(c_int), intent(in) :: res
        character(len=:), allocatable :: s
        s = from_c(insitu_c_result_string(res))
    end function

    function insitu_version() result(s)
        character(len=:), allocatable :: s
        s = from_c(insitu_c_version())
    end function

    subroutine insitu_version_numbers(major, minor, patch)
        integer(c_int), intent(out) :: major, minor, patch
        call insitu_c_version_numbers(major, minor, patch)
    end subroutine

    function grid_common(ctx, shp, dtype, values, origin, spacing, name) result(r)
        type(c_ptr), intent(in) :: ctx
        integer, intent(in) :: shp(3)
        integer(c_int), intent(in) :: dtype
        type(c_ptr), intent(in) :: values
        real(c_double), intent(in) :: origin(3), spacing(3)
        character(len=*), intent(in), optional :: name
        integer(c_int) :: r
        type(insitu_grid_c) :: g
        integer :: i
        g%dims = int(shp, c_int64_t)
        g%origin = origin
        g%spacing = spacing
        g%dtype = dtype
        g%values = values
        if (present(name)) then
            if (len(name) >= size(grid_name_buf)) then
                r = INSITU_ERR_INVALID_ARGUMENT
                return
            end if
            do i = 1, len(name)
                grid_name_buf(i) = name(i:i)
            end do
            grid_name_buf(len(name) + 1) = c_null_char
            g%name = c_loc(grid_name_buf)
        end if
        r = insitu_c_set_grid(ctx, g)
    end function

    ! insitu_set_grid(ctx, values(nx,ny,nz), origin, spacing [, name]): origin is the centre of
    ! values(1,1,1); real(c_double) or real(c_float) values, borrowed until insitu_step.
    function set_grid_r8(ctx, values, origin, spacing, name) result(r)
        type(c_ptr), intent(in) :: ctx
        real(c_double), intent(in), contiguous, target :: values(:,:,:)
        real(c_double), intent(in) :: origin(3), spacing(3)
        character(len=*), intent(in), optional :: name
        integer(c_int) :: r
        if (size(values) == 0) then
            r = grid_common(ctx, shape(values), INSITU_FLOAT64, c_null_ptr, origin, spacing, name)
        else
            r = grid_common(ctx, shape(values), INSITU_FLOAT64, c_loc(values), origin, spacing, name)
        end if
    end function

    function set_grid_r4(ctx, values, origin, spacing, name) result(r)
        type(c_ptr), intent(in) :: ctx
        real(c_float), intent(in), contiguous, target :: values(:,:,:)
        real(c_double), intent(in) :: origin(3), spacing(3)
        character(len=*), intent(in), optional :: name
        integer(c_int) :: r
        if (size(values) == 0) then
            r = grid_common(ctx, shape(values), INSITU_FLOAT32, c_null_ptr, origin, spacing, name)
        else
            r = grid_common(ctx, shape(values), INSITU_FLOAT32, c_loc(values), origin, spacing, name)
        end if
    end function

    ! insitu_attribute(name, values): an attribute for insitu_set_particles (see the type).
    function attribute_r8(name, values) result(a)
        character(len=*), intent(in) :: name
        real(c_double), intent(in), contiguous, target :: values(:)
        type(insitu_attribute_f) :: a
        integer :: i
        do i = 1, min(len(name), size(a%cname) - 1)
            a%cname(i) = name(i:i)
        end do
        a%dtype = INSITU_FLOAT64
        if (size(values) > 0) a%values = c_loc(values)
    end function

    function attribute_r4(name, values) result(a)
        character(len=*), intent(in) :: name
        real(c_float), intent(in), contiguous, target :: values(:)
        type(insitu_attribute_f) :: a
        integer :: i
        do i = 1, min(len(name), size(a%cname) - 1)
            a%cname(i) = name(i:i)
        end do
        a%dtype = INSITU_FLOAT32
        if (size(values) > 0) a%values = c_loc(values)
    end function

    ! The part of every particle wrapper after the positions: radii, ids, attributes.
    function particles_common(ctx, p, radius_ptr, radius_dtype, constant_radius, ids, attributes) result(r)
        type(c_ptr), intent(in) :: ctx
        type(insitu_particles_c), intent(inout) :: p
        type(c_ptr), intent(in) :: radius_ptr
        integer(c_int), intent(in) :: radius_dtype
        real(c_double), intent(in), optional :: constant_radius
        integer(c_int64_t), intent(in), optional, contiguous, target :: ids(:)
        type(insitu_attribute_f), intent(in), optional, target :: attributes(:)
        integer(c_int) :: r
        type(insitu_attribute_c), allocatable, target :: ca(:)
        integer :: i
        p%radius = radius_ptr
        p%radius_dtype = radius_dtype
        if (present(constant_radius)) p%constant_radius = constant_radius
        if (present(ids)) then
            if (size(ids) /= int(p%count)) then
                r = INSITU_ERR_INVALID_ARGUMENT
                return
            end if
            if (size(ids) > 0) p%ids = c_loc(ids)
        end if
        if (present(attributes)) then
            ! insitu copies this array of structs; the names and values stay borrowed.
            allocate(ca(size(attributes)))
            do i = 1, size(attributes)
                ca(i)%name = c_loc(attributes(i)%cname)
                ca(i)%dtype = attributes(i)%dtype
                ca(i)%values = attributes(i)%values
            end do
            p%attribute_count = int(size(attributes), c_size_t)
            if (size(ca) > 0) p%attributes = c_loc(ca)
        end if
        r = insitu_c_set_particles(ctx, p)
    end function

    ! insitu_set_particles(ctx, x, y, z [, radius] [, constant_radius] [, ids] [, attributes]):
    ! positions as three arrays; radius per particle of the same kind, or constant_radius.
    function set_particles_r8(ctx, x, y, z, radius, constant_radius, ids, attributes) result(r)
        type(c_ptr), intent(in) :: ctx
        real(c_double), intent(in), contiguous, target :: x(:), y(:), z(:)
        real(c_double), intent(in), optional, contiguous, target :: radius(:)
        real(c_double), intent(in), optional :: constant_radius
        integer(c_int64_t), intent(in), optional, contiguous, target :: ids(:)
        type(insitu_attribute_f), intent(in), optional, target :: attributes(:)
        integer(c_int) :: r
        type(insitu_particles_c) :: p
        type(c_ptr) :: rp
        if (size(y) /= size(x) .or. size(z) /= size(x)) then
            r = INSITU_ERR_INVALID_ARGUMENT
            return
        end if
        p%count = int(size(x), c_size_t)
        p%position_dtype = INSITU_FLOAT64
        if (size(x) > 0) then
            p%x = c_loc(x)
            p%y = c_loc(y)
            p%z = c_loc(z)
        end if
        rp = c_null_ptr
        if (present(radius)) then
            if (size(radius) /= size(x)) then
                r = INSITU_ERR_INVALID_ARGUMENT
                return
            end if
            if (size(radius) > 0) rp = c_loc(radius)
        end if
        r = particles_common(ctx, p, rp, INSITU_FLOAT64, constant_radius, ids, attributes)
    end function

    function set_particles_r4(ctx, x, y, z, radius, constant_radius, ids, attributes) result(r)
        type(c_ptr), intent(in) :: ctx
        real(c_float), intent(in), contiguous, target :: x(:), y(:), z(:)
        real(c_float), intent(in), optional, contiguous, target :: radius(:)
        real(c_double), intent(in), optional :: constant_radius
        integer(c_int64_t), intent(in), optional, contiguous, target :: ids(:)
        type(insitu_attribute_f), intent(in), optional, target :: attributes(:)
        integer(c_int) :: r
        type(insitu_particles_c) :: p
        type(c_ptr) :: rp
        if (size(y) /= size(x) .or. size(z) /= size(x)) then
            r = INSITU_ERR_INVALID_ARGUMENT
            return
        end if
        p%count = int(size(x), c_size_t)
        p%position_dtype = INSITU_FLOAT32
        if (size(x) > 0) then
            p%x = c_loc(x)
            p%y = c_loc(y)
            p%z = c_loc(z)
        end if
        rp = c_null_ptr
        if (present(radius)) then
            if (size(radius) /= size(x)) then
                r = INSITU_ERR_INVALID_ARGUMENT
                return
            end if
            if (size(radius) > 0) rp = c_loc(radius)
        end if
        r = particles_common(ctx, p, rp, INSITU_FLOAT32, constant_radius, ids, attributes)
    end function

    ! insitu_set_particles_xyz(ctx, pos(3, n) ...): interleaved positions, as above otherwise.
    function set_particles_xyz_r8(ctx, pos, radius, constant_radius, ids, attributes) result(r)
        type(c_ptr), intent(in) :: ctx
        real(c_double), intent(in), contiguous, target :: pos(:,:)
        real(c_double), intent(in), optional, contiguous, target :: radius(:)
        real(c_double), intent(in), optional :: constant_radius
        integer(c_int64_t), intent(in), optional, contiguous, target :: ids(:)
        type(insitu_attribute_f), intent(in), optional, target :: attributes(:)
        integer(c_int) :: r
        type(insitu_particles_c) :: p
        type(c_ptr) :: rp
        if (size(pos, 1) /= 3) then
            r = INSITU_ERR_INVALID_ARGUMENT
            return
        end if
        p%count = int(size(pos, 2), c_size_t)
        p%position_dtype = INSITU_FLOAT64
        if (size(pos) > 0) p%xyz = c_loc(pos)
        rp = c_null_ptr
        if (present(radius)) then
            if (size(radius) /= size(pos, 2)) then
                r = INSITU_ERR_INVALID_ARGUMENT
                return
            end if
            if (size(radius) > 0) rp = c_loc(radius)
        end if
        r = particles_common(ctx, p, rp, INSITU_FLOAT64, constant_radius, ids, attributes)
    end function

    function set_particles_xyz_r4(ctx, pos, radius, constant_radius, ids, attributes) result(r)
        type(c_ptr), intent(in) :: ctx
        real(c_float), intent(in), contiguous, target :: pos(:,:)
        real(c_float), intent(in), optional, contiguous, target :: radius(:)
        real(c_double), intent(in), optional :: constant_radius
        integer(c_int64_t), intent(in), optional, contiguous, target :: ids(:)
        type(insitu_attribute_f), intent(in), optional, target :: attributes(:)
        integer(c_int) :: r
        type(insitu_particles_c) :: p
        type(c_ptr) :: rp
        if (size(pos, 1) /= 3) then
            r = INSITU_ERR_INVALID_ARGUMENT
            return
        end if
        p%count = int(size(pos, 2), c_size_t)
        p%position_dtype = INSITU_FLOAT32
        if (size(pos) > 0) p%xyz = c_loc(pos)
        rp = c_null_ptr
        if (present(radius)) then
            if (size(radius) /= size(pos, 2)) then
                r = INSITU_ERR_INVALID_ARGUMENT
                return
            end if
            if (size(radius) > 0) rp = c_loc(radius)
        end if
        r = particles_common(ctx, p, rp, INSITU_FLOAT32, constant_radius, ids, attributes)
    end function

    ! insitu_step(ctx, step, time): step of any integer kind 4 or 8.
    function step_i8(ctx, step, time) result(r)
        type(c_ptr), intent(in) :: ctx
        integer(c_int64_t), intent(in) :: step
        real(c_double), intent(in) :: time
        integer(c_int) :: r
        r = insitu_c_step(ctx, step, time)
    end function

    function step_i4(ctx, step, time) result(r)
        type(c_ptr), intent(in) :: ctx
        integer(c_int), intent(in) :: step
        real(c_double), intent(in) :: time
        integer(c_int) :: r
        r = insitu_c_step(ctx, int(step, c_int64_t), time)
    end function

    function insitu_get_step_stats(ctx, stats) result(r)
        type(c_ptr), intent(in) :: ctx
        type(insitu_step_stats_c), intent(out) :: stats
        integer(c_int) :: r
        r = insitu_c_get_step_stats(ctx, stats)
    end function

end module insitu
