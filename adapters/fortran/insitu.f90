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
! must stay allocated, unmoved and unchanged until the next insitu_step returns: pass arrays
! that have the TARGET attribute, not expressions or temporaries. A contiguous array (or
! contiguous section) is borrowed as it is, no copy. A non-contiguous section, such as the
! interior of an array with ghost cells, density0(xa:xb, ya:yb, za:zb), or x(1:n:2), is copied
! by the wrapper into memory the module owns for that context (insitu_attribute borrows a
! section with a positive step with its stride, and copies one with a negative step into the
! attribute object), kept until the next hand-over of the same argument or insitu_destroy:
! it costs a copy of the section each call, and is never a pointer to a compiler's temporary
! (which a `contiguous` dummy would have made and freed before insitu_step read it). The
! dummies are therefore not `contiguous`; contiguity is found from the elements' addresses.
! The copying path keeps its buffers in module variables: two threads that hand
! non-contiguous sections to two contexts at the same time must take turns (a mutex around
! the calls); contiguous arrays touch no module state.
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
        INSITU_ERR_OVERFLOW = 11, INSITU_ERR_INTERNAL = 12, INSITU_ERR_LIMIT = 13, &
        INSITU_ERR_FORKED = 14
    ! insitu_dtype
    integer(c_int), parameter, public :: INSITU_FLOAT32 = 1, INSITU_FLOAT64 = 2, &
        INSITU_INT32 = 3, INSITU_UINT32 = 4, INSITU_INT64 = 5, INSITU_UINT64 = 6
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
        integer(c_size_t) :: ids_stride = 0      ! bytes between ids; 0: packed
        integer(c_int) :: ids_dtype = 0          ! 0: INSITU_INT64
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
        ! a section with a positive step (w(1:n:2)) is borrowed with a stride in bytes; one
        ! with a negative step is copied here (values is then resolved at insitu_set_particles)
        integer(c_size_t) :: stride = 0
        real(c_double), allocatable :: copy_d(:)
        real(c_float), allocatable :: copy_f(:)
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

    ! Copies of non-contiguous sections, per context and argument (see "Borrowing"). Pointer
    ! components, so that growing the table moves no copy a context has handed over.
    integer, parameter :: SLOT_GRID = 1, SLOT_X = 2, SLOT_Y = 3, SLOT_Z = 4, SLOT_RADIUS = 5, &
        SLOT_POS = 6, SLOT_IDS = 7, NSLOTS = 7
    type held_buffers
        type(c_ptr) :: ctx = c_null_ptr
        real(c_double), pointer :: d(:) => null()
        real(c_float), pointer :: f(:) => null()
        integer(c_int64_t), pointer :: i(:) => null()
    end type
    type(held_buffers), allocatable, save :: held(:, :)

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

    ! The row of `held` for ctx (a new one if create is true; 0 if none).
    function held_row(ctx, create) result(k)
        type(c_ptr), intent(in) :: ctx
        logical, intent(in) :: create
        integer :: k, n
        type(held_buffers), allocatable :: grown(:, :)
        if (.not. allocated(held)) allocate(held(NSLOTS, 0))
        do k = 1, size(held, 2)
            if (c_associated(held(1, k)%ctx, ctx)) return
        end do
        k = 0
        if (.not. create) return
        do k = 1, size(held, 2)
            if (.not. c_associated(held(1, k)%ctx)) then
                held(:, k)%ctx = ctx
                return
            end if
        end do
        n = size(held, 2)
        allocate(grown(NSLOTS, n + 4))
        grown(:, 1:n) = held
        call move_alloc(grown, held)
        k = n + 1
        held(:, k)%ctx = ctx
    end function

    ! Module-owned buffers of n elements for (ctx, slot), reused while the size is the same.
    function held_d(ctx, slot, n) result(p)
        type(c_ptr), intent(in) :: ctx
        integer, intent(in) :: slot, n
        real(c_double), pointer :: p(:)
        integer :: k
        k = held_row(ctx, .true.)
        if (associated(held(slot, k)%d)) then
            if (size(held(slot, k)%d) /= n) deallocate(held(slot, k)%d)
        end if
        if (.not. associated(held(slot, k)%d)) allocate(held(slot, k)%d(n))
        p => held(slot, k)%d
    end function

    function held_f(ctx, slot, n) result(p)
        type(c_ptr), intent(in) :: ctx
        integer, intent(in) :: slot, n
        real(c_float), pointer :: p(:)
        integer :: k
        k = held_row(ctx, .true.)
        if (associated(held(slot, k)%f)) then
            if (size(held(slot, k)%f) /= n) deallocate(held(slot, k)%f)
        end if
        if (.not. associated(held(slot, k)%f)) allocate(held(slot, k)%f(n))
        p => held(slot, k)%f
    end function

    function held_i(ctx, slot, n) result(p)
        type(c_ptr), intent(in) :: ctx
        integer, intent(in) :: slot, n
        integer(c_int64_t), pointer :: p(:)
        integer :: k
        k = held_row(ctx, .true.)
        if (associated(held(slot, k)%i)) then
            if (size(held(slot, k)%i) /= n) deallocate(held(slot, k)%i)
        end if
        if (.not. associated(held(slot, k)%i)) allocate(held(slot, k)%i(n))
        p => held(slot, k)%i
    end function

    subroutine release_held(ctx)
        type(c_ptr), intent(in) :: ctx
        integer :: k, s
        k = held_row(ctx, .false.)
        if (k == 0) return
        do s = 1, NSLOTS
            if (associated(held(s, k)%d)) deallocate(held(s, k)%d)
            if (associated(held(s, k)%f)) deallocate(held(s, k)%f)
            if (associated(held(s, k)%i)) deallocate(held(s, k)%i)
            held(s, k)%ctx = c_null_ptr
        end do
    end subroutine

    ! Whether n elements of es bytes from first to last are contiguous: with every stride
    ! positive, the span is (n - 1) * es exactly when there are no gaps.
    logical function spans_contiguous(first, last, n, es)
        type(c_ptr), intent(in) :: first, last
        integer, intent(in) :: n, es
        integer(c_intptr_t) :: a, b
        a = transfer(first, a)
        b = transfer(last, b)
        spans_contiguous = (b - a) == int(n - 1, c_intptr_t) * int(es, c_intptr_t)
    end function

    ! c_loc of a 1-D array's elements, copied into (ctx, slot) when they are not contiguous.
    function loc_d1(ctx, slot, v) result(p)
        type(c_ptr), intent(in) :: ctx
        integer, intent(in) :: slot
        real(c_double), intent(in), target :: v(:)
        type(c_ptr) :: p
        real(c_double), pointer :: h(:)
        p = c_null_ptr
        if (size(v) == 0) return
        if (spans_contiguous(c_loc(v(1)), c_loc(v(size(v))), size(v), 8)) then
            p = c_loc(v(1))
        else
            h => held_d(ctx, slot, size(v))
            h = v
            p = c_loc(h(1))
        end if
    end function

    function loc_f1(ctx, slot, v) result(p)
        type(c_ptr), intent(in) :: ctx
        integer, intent(in) :: slot
        real(c_float), intent(in), target :: v(:)
        type(c_ptr) :: p
        real(c_float), pointer :: h(:)
        p = c_null_ptr
        if (size(v) == 0) return
        if (spans_contiguous(c_loc(v(1)), c_loc(v(size(v))), size(v), 4)) then
            p = c_loc(v(1))
        else
            h => held_f(ctx, slot, size(v))
            h = v
            p = c_loc(h(1))
        end if
    end function

    function loc_i1(ctx, slot, v) result(p)
        type(c_ptr), intent(in) :: ctx
        integer, intent(in) :: slot
        integer(c_int64_t), intent(in), target :: v(:)
        type(c_ptr) :: p
        integer(c_int64_t), pointer :: h(:)
        p = c_null_ptr
        if (size(v) == 0) return
        if (spans_contiguous(c_loc(v(1)), c_loc(v(size(v))), size(v), 8)) then
            p = c_loc(v(1))
        else
            h => held_i(ctx, slot, size(v))
            h = v
            p = c_loc(h(1))
        end if
    end function

    ! c_loc of pos(3, n), copied into (ctx, SLOT_POS) when it is not contiguous.
    function loc_d2(ctx, v) result(p)
        type(c_ptr), intent(in) :: ctx
        real(c_double), intent(in), target :: v(:,:)
        type(c_ptr) :: p
        real(c_double), pointer :: h(:), h2(:,:)
        integer :: n(2)
        p = c_null_ptr
        n = shape(v)
        if (size(v) == 0) return
        if (spans_contiguous(c_loc(v(1, 1)), c_loc(v(n(1), n(2))), size(v), 8)) then
            p = c_loc(v(1, 1))
        else
            h => held_d(ctx, SLOT_POS, size(v))
            h2(1:n(1), 1:n(2)) => h
            h2 = v
            p = c_loc(h(1))
        end if
    end function

    function loc_f2(ctx, v) result(p)
        type(c_ptr), intent(in) :: ctx
        real(c_float), intent(in), target :: v(:,:)
        type(c_ptr) :: p
        real(c_float), pointer :: h(:), h2(:,:)
        integer :: n(2)
        p = c_null_ptr
        n = shape(v)
        if (size(v) == 0) return
        if (spans_contiguous(c_loc(v(1, 1)), c_loc(v(n(1), n(2))), size(v), 4)) then
            p = c_loc(v(1, 1))
        else
            h => held_f(ctx, SLOT_POS, size(v))
            h2(1:n(1), 1:n(2)) => h
            h2 = v
            p = c_loc(h(1))
        end if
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
        if (c_associated(ctx)) call release_held(ctx)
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
        real(c_double), intent(in), target :: values(:,:,:)
        real(c_double), intent(in) :: origin(3), spacing(3)
        character(len=*), intent(in), optional :: name
        integer(c_int) :: r
        real(c_double), pointer :: h(:), h3(:,:,:)
        integer :: n(3)
        n = shape(values)
        if (size(values) == 0) then
            r = grid_common(ctx, n, INSITU_FLOAT64, c_null_ptr, origin, spacing, name)
        else if (spans_contiguous(c_loc(values(1, 1, 1)), c_loc(values(n(1), n(2), n(3))), size(values), 8)) then
            r = grid_common(ctx, n, INSITU_FLOAT64, c_loc(values(1, 1, 1)), origin, spacing, name)
        else
            ! a section (ghost cells cut off): copied, see "Borrowing"
            h => held_d(ctx, SLOT_GRID, size(values))
            h3(1:n(1), 1:n(2), 1:n(3)) => h
            h3 = values
            r = grid_common(ctx, n, INSITU_FLOAT64, c_loc(h(1)), origin, spacing, name)
        end if
    end function

    function set_grid_r4(ctx, values, origin, spacing, name) result(r)
        type(c_ptr), intent(in) :: ctx
        real(c_float), intent(in), target :: values(:,:,:)
        real(c_double), intent(in) :: origin(3), spacing(3)
        character(len=*), intent(in), optional :: name
        integer(c_int) :: r
        real(c_float), pointer :: h(:), h3(:,:,:)
        integer :: n(3)
        n = shape(values)
        if (size(values) == 0) then
            r = grid_common(ctx, n, INSITU_FLOAT32, c_null_ptr, origin, spacing, name)
        else if (spans_contiguous(c_loc(values(1, 1, 1)), c_loc(values(n(1), n(2), n(3))), size(values), 4)) then
            r = grid_common(ctx, n, INSITU_FLOAT32, c_loc(values(1, 1, 1)), origin, spacing, name)
        else
            h => held_f(ctx, SLOT_GRID, size(values))
            h3(1:n(1), 1:n(2), 1:n(3)) => h
            h3 = values
            r = grid_common(ctx, n, INSITU_FLOAT32, c_loc(h(1)), origin, spacing, name)
        end if
    end function

    ! insitu_attribute(name, values): an attribute for insitu_set_particles (see the type).
    ! A section with a positive step is borrowed with its stride; one with a negative step is
    ! copied into the attribute object itself.
    function attribute_r8(name, values) result(a)
        character(len=*), intent(in) :: name
        real(c_double), intent(in), target :: values(:)
        type(insitu_attribute_f) :: a
        integer :: i
        integer(c_intptr_t) :: d
        do i = 1, min(len(name), size(a%cname) - 1)
            a%cname(i) = name(i:i)
        end do
        a%dtype = INSITU_FLOAT64
        if (size(values) == 0) return
        d = 0
        if (size(values) > 1) d = transfer(c_loc(values(2)), d) - transfer(c_loc(values(1)), d)
        if (size(values) == 1 .or. d == 8) then
            a%values = c_loc(values(1))
        else if (d > 0) then
            a%values = c_loc(values(1))
            a%stride = int(d, c_size_t)
        else
            a%copy_d = values
        end if
    end function

    function attribute_r4(name, values) result(a)
        character(len=*), intent(in) :: name
        real(c_float), intent(in), target :: values(:)
        type(insitu_attribute_f) :: a
        integer :: i
        integer(c_intptr_t) :: d
        do i = 1, min(len(name), size(a%cname) - 1)
            a%cname(i) = name(i:i)
        end do
        a%dtype = INSITU_FLOAT32
        if (size(values) == 0) return
        d = 0
        if (size(values) > 1) d = transfer(c_loc(values(2)), d) - transfer(c_loc(values(1)), d)
        if (size(values) == 1 .or. d == 4) then
            a%values = c_loc(values(1))
        else if (d > 0) then
            a%values = c_loc(values(1))
            a%stride = int(d, c_size_t)
        else
            a%copy_f = values
        end if
    end function

    ! The part of every particle wrapper after the positions: radii, ids, attributes.
    function particles_common(ctx, p, radius_ptr, radius_dtype, constant_radius, ids, attributes) result(r)
        type(c_ptr), intent(in) :: ctx
        type(insitu_particles_c), intent(inout) :: p
        type(c_ptr), intent(in) :: radius_ptr
        integer(c_int), intent(in) :: radius_dtype
        real(c_double), intent(in), optional :: constant_radius
        integer(c_int64_t), intent(in), optional, target :: ids(:)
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
            p%ids = loc_i1(ctx, SLOT_IDS, ids)
        end if
        if (present(attributes)) then
            ! insitu copies this array of structs; the names and values stay borrowed.
            allocate(ca(size(attributes)))
            do i = 1, size(attributes)
                ca(i)%name = c_loc(attributes(i)%cname)
                ca(i)%dtype = attributes(i)%dtype
                ca(i)%values = attributes(i)%values
                ca(i)%stride = attributes(i)%stride
                ! the copy lives in the caller's attribute object (TARGET, until the step)
                if (allocated(attributes(i)%copy_d)) then
                    if (size(attributes(i)%copy_d) > 0) ca(i)%values = c_loc(attributes(i)%copy_d(1))
                end if
                if (allocated(attributes(i)%copy_f)) then
                    if (size(attributes(i)%copy_f) > 0) ca(i)%values = c_loc(attributes(i)%copy_f(1))
                end if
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
        real(c_double), intent(in), target :: x(:), y(:), z(:)
        real(c_double), intent(in), optional, target :: radius(:)
        real(c_double), intent(in), optional :: constant_radius
        integer(c_int64_t), intent(in), optional, target :: ids(:)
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
        p%x = loc_d1(ctx, SLOT_X, x)
        p%y = loc_d1(ctx, SLOT_Y, y)
        p%z = loc_d1(ctx, SLOT_Z, z)
        rp = c_null_ptr
        if (present(radius)) then
            if (size(radius) /= size(x)) then
                r = INSITU_ERR_INVALID_ARGUMENT
                return
            end if
            rp = loc_d1(ctx, SLOT_RADIUS, radius)
        end if
        r = particles_common(ctx, p, rp, INSITU_FLOAT64, constant_radius, ids, attributes)
    end function

    function set_particles_r4(ctx, x, y, z, radius, constant_radius, ids, attributes) result(r)
        type(c_ptr), intent(in) :: ctx
        real(c_float), intent(in), target :: x(:), y(:), z(:)
        real(c_float), intent(in), optional, target :: radius(:)
        real(c_double), intent(in), optional :: constant_radius
        integer(c_int64_t), intent(in), optional, target :: ids(:)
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
        p%x = loc_f1(ctx, SLOT_X, x)
        p%y = loc_f1(ctx, SLOT_Y, y)
        p%z = loc_f1(ctx, SLOT_Z, z)
        rp = c_null_ptr
        if (present(radius)) then
            if (size(radius) /= size(x)) then
                r = INSITU_ERR_INVALID_ARGUMENT
                return
            end if
            rp = loc_f1(ctx, SLOT_RADIUS, radius)
        end if
        r = particles_common(ctx, p, rp, INSITU_FLOAT32, constant_radius, ids, attributes)
    end function

    ! insitu_set_particles_xyz(ctx, pos(3, n) ...): interleaved positions, as above otherwise.
    function set_particles_xyz_r8(ctx, pos, radius, constant_radius, ids, attributes) result(r)
        type(c_ptr), intent(in) :: ctx
        real(c_double), intent(in), target :: pos(:,:)
        real(c_double), intent(in), optional, target :: radius(:)
        real(c_double), intent(in), optional :: constant_radius
        integer(c_int64_t), intent(in), optional, target :: ids(:)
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
        p%xyz = loc_d2(ctx, pos)
        rp = c_null_ptr
        if (present(radius)) then
            if (size(radius) /= size(pos, 2)) then
                r = INSITU_ERR_INVALID_ARGUMENT
                return
            end if
            rp = loc_d1(ctx, SLOT_RADIUS, radius)
        end if
        r = particles_common(ctx, p, rp, INSITU_FLOAT64, constant_radius, ids, attributes)
    end function

    function set_particles_xyz_r4(ctx, pos, radius, constant_radius, ids, attributes) result(r)
        type(c_ptr), intent(in) :: ctx
        real(c_float), intent(in), target :: pos(:,:)
        real(c_float), intent(in), optional, target :: radius(:)
        real(c_double), intent(in), optional :: constant_radius
        integer(c_int64_t), intent(in), optional, target :: ids(:)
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
        p%xyz = loc_f2(ctx, pos)
        rp = c_null_ptr
        if (present(radius)) then
            if (size(radius) /= size(pos, 2)) then
                r = INSITU_ERR_INVALID_ARGUMENT
                return
            end if
            rp = loc_f1(ctx, SLOT_RADIUS, radius)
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
