! test_fortran_api.f90 -- the `insitu` Fortran module: struct layouts against C's, errors and
! strings through the wrappers, and one rendered step whose statistics come back.
! Usage: test_fortran_api CASE (layout | errors | render | sections); exit 0 pass, 1 fail.
! The log callback must be a module procedure: C calls it through c_funloc.
module test_fortran_log
    use, intrinsic :: iso_c_binding
    implicit none
    integer :: log_calls = 0
    character(len=512) :: last_log = ""
contains
    subroutine on_log(user, level, message) bind(c)
        type(c_ptr), value :: user
        integer(c_int), value :: level
        type(c_ptr), value :: message
        character(kind=c_char), pointer :: chars(:)
        integer :: i
        interface
            function strlen(s) bind(c) result(n)
                import :: c_ptr, c_size_t
                type(c_ptr), value :: s
                integer(c_size_t) :: n
            end function
        end interface
        if (c_associated(user) .or. level < 0) return
        log_calls = log_calls + 1
        call c_f_pointer(message, chars, [int(strlen(message))])
        last_log = ""
        do i = 1, min(size(chars), len(last_log))
            last_log(i:i) = chars(i)
        end do
    end subroutine
end module test_fortran_log

program test_fortran_api
    use, intrinsic :: iso_c_binding
    use insitu
    use test_fortran_log
    implicit none
    interface
        function insitu_test_sizeof(which) bind(c) result(n)
            import :: c_int, c_size_t
            integer(c_int), value :: which
            integer(c_size_t) :: n
        end function
    end interface
    character(len=64) :: which
    integer :: failures = 0
    call get_command_argument(1, which)
    select case (trim(which))
    case ("layout")
        call layout()
    case ("errors")
        call errors()
    case ("render")
        call render()
    case ("sections")
        call sections()
    case default
        print '(2a)', "unknown case ", trim(which)
        stop 2
    end select
    if (failures > 0) then
        print '(a, i0, a)', "FAIL ", failures, " checks"
        stop 1
    end if
    print '(2a)', "PASS ", trim(which)

contains

    subroutine check(ok, what)
        logical, intent(in) :: ok
        character(len=*), intent(in) :: what
        if (.not. ok) then
            print '(2a)', "CHECK failed: ", what
            failures = failures + 1
        end if
    end subroutine

    subroutine check_size(got, which, what)
        integer(c_size_t), intent(in) :: got
        integer(c_int), intent(in) :: which
        character(len=*), intent(in) :: what
        integer(c_size_t) :: want
        want = insitu_test_sizeof(which)
        print '(a, a, i0, a, i0)', what, ": Fortran ", got, ", C ", want
        call check(got == want, what)
    end subroutine

    subroutine layout()
        type(insitu_desc_c), target :: d
        type(insitu_grid_c), target :: g
        type(insitu_attribute_c) :: a
        type(insitu_particles_c), target :: p
        type(insitu_step_stats_c), target :: s
        integer(c_intptr_t) :: base
        call check_size(c_sizeof(d), 0_c_int, "sizeof(insitu_desc)")
        call check_size(c_sizeof(g), 1_c_int, "sizeof(insitu_grid)")
        call check_size(c_sizeof(a), 2_c_int, "sizeof(insitu_attribute)")
        call check_size(c_sizeof(p), 3_c_int, "sizeof(insitu_particles)")
        call check_size(c_sizeof(s), 4_c_int, "sizeof(insitu_step_stats)")
        base = transfer(c_loc(p), base)
        call check_size(int(transfer(c_loc(p%constant_radius), base) - base, c_size_t), 5_c_int, &
                        "offsetof(insitu_particles, constant_radius)")
        call check_size(int(transfer(c_loc(p%ids_dtype), base) - base, c_size_t), 8_c_int, &
                        "offsetof(insitu_particles, ids_dtype)")
        base = transfer(c_loc(s), base)
        call check_size(int(transfer(c_loc(s%render_ms), base) - base, c_size_t), 6_c_int, &
                        "offsetof(insitu_step_stats, render_ms)")
        base = transfer(c_loc(g), base)
        call check_size(int(transfer(c_loc(g%values), base) - base, c_size_t), 7_c_int, &
                        "offsetof(insitu_grid, values)")
    end subroutine

    subroutine errors()
        type(c_ptr) :: vis
        integer(c_int) :: r, major, minor, patch
        real(c_double), target :: v(2, 2, 2) = 1
        real(c_double), target :: x(3) = 0
        character(len=:), allocatable :: msg
        character(len=32) :: ver
        r = insitu_create(vis, params_text="[output]" // new_line("a") // "bogus = 1" // new_line("a"), &
                          params_name="fortran.ini")
        msg = insitu_last_error()
        print '(a, i0, 2a)', "bad params: result ", r, ", message: ", msg
        call check(r == INSITU_ERR_PARAMS, "bad params give INSITU_ERR_PARAMS")
        call check(.not. c_associated(vis), "a failed create leaves c_null_ptr")
        call check(index(msg, "fortran.ini:2") > 0, "the message names fortran.ini:2")
        call check(index(msg, "bogus") > 0, "the message names the key")
        ! every call with the null handle returns INSITU_ERR_INVALID_ARGUMENT
        call check(insitu_set_grid(vis, v, [0d0, 0d0, 0d0], [1d0, 1d0, 1d0]) == INSITU_ERR_INVALID_ARGUMENT, &
                   "set_grid(null)")
        call check(insitu_set_particles(vis, x, x, x, constant_radius=1d0) == INSITU_ERR_INVALID_ARGUMENT, &
                   "set_particles(null)")
        call check(insitu_step(vis, 1, 0d0) == INSITU_ERR_INVALID_ARGUMENT, "step(null)")
        call insitu_destroy(vis)
        msg = insitu_result_string(INSITU_ERR_CALL_ORDER)
        print '(2a)', "result string: ", msg
        call check(index(msg, "INSITU_ERR_CALL_ORDER") == 1, "insitu_result_string")
        call insitu_version_numbers(major, minor, patch)
        write (ver, '(i0, ".", i0, ".", i0)') major, minor, patch
        print '(4a)', "version ", insitu_version(), " numbers ", trim(ver)
        call check(insitu_version() == trim(ver), "insitu_version matches insitu_version_numbers")
    end subroutine

    ! The bytes of a file, or an empty array.
    function file_bytes(path) result(b)
        character(len=*), intent(in) :: path
        integer(1), allocatable :: b(:)
        integer :: u, n, ios
        open(newunit=u, file=path, access="stream", form="unformatted", status="old", action="read", iostat=ios)
        if (ios /= 0) then
            allocate(b(0))
            return
        end if
        inquire(unit=u, size=n)
        allocate(b(n))
        read(u, iostat=ios) b
        close(u)
    end function

    ! Non-contiguous sections, the natural CloverLeaf3D call: the interior of an array with
    ! ghost cells, density0(1:8, 1:6, 1:4) of density0(0:9, 0:7, 0:5), and every other
    ! particle, x(1:9:2). Run under MALLOC_PERTURB_ (CTest sets it): a pointer to a freed
    ! compiler temporary would read perturbed bytes at the step. The frame must be the frame
    ! of contiguous copies of the same data, byte for byte but the header's step number, and the
    ! grid's auto range that of the interior.
    subroutine sections()
        type(c_ptr) :: vis
        integer(c_int) :: r
        real(c_double), allocatable, target :: density0(:,:,:), interior(:,:,:)
        real(c_double), allocatable, target :: x(:), y(:), z(:), rad(:), w(:), pos(:,:)
        real(c_double), allocatable, target :: xc(:), yc(:), zc(:), radc(:), wc(:)
        type(insitu_attribute_f), allocatable, target :: attrs(:)
        type(insitu_step_stats_c) :: st
        integer(1), allocatable :: a(:), b(:)
        character(len=*), parameter :: nl = new_line("a")
        integer :: i, j, k, ndiff
        r = insitu_create(vis, params_text="[output]" // nl // "directory = fortran_sections" // nl // &
            "pattern = f_{step}.exr" // nl // "compression = none" // nl // &
            "[camera c]" // nl // "position = 2, 1.5, 2.5" // nl // "look_at = 0.5, 0.5, 0.5" // nl // &
            "width = 32" // nl // "height = 24" // nl // "[grid]" // nl // &
            "[particles]" // nl // "color_by = w" // nl)
        call check(r == INSITU_OK, "create: " // insitu_last_error())
        if (r /= INSITU_OK) return
        allocate(density0(0:9, 0:7, 0:5))
        density0 = 1d6 ! ghost cells: far outside the interior's range
        do k = 1, 4
            do j = 1, 6
                do i = 1, 8
                    density0(i, j, k) = real(i + 10 * j + 100 * k, c_double)
                end do
            end do
        end do
        allocate(x(10), y(10), z(10), rad(10), w(10))
        do i = 1, 10
            x(i) = 0.08d0 * i
            y(i) = 0.3d0 + 0.04d0 * i
            z(i) = 0.5d0
            rad(i) = 0.05d0 + 0.01d0 * mod(i, 3)
            w(i) = real(i, c_double)
        end do
        attrs = [insitu_attribute("w", w(1:9:2))]
        r = insitu_set_grid(vis, density0(1:8, 1:6, 1:4), [0.0625d0, 0.0833d0, 0.125d0], [0.125d0, 0.1667d0, 0.25d0])
        call check(r == INSITU_OK, "set_grid of a section: " // insitu_last_error(vis))
        r = insitu_set_particles(vis, x(1:9:2), y(1:9:2), z(1:9:2), radius=rad(1:9:2), attributes=attrs)
        call check(r == INSITU_OK, "set_particles of sections: " // insitu_last_error(vis))
        call scribble()
        r = insitu_step(vis, 1, 0.5d0)
        call check(r == INSITU_OK, "step of sections: " // insitu_last_error(vis))
        r = insitu_get_step_stats(vis, st)
        print '(a, 2es12.4, a, i0)', "sections: grid range ", st%grid_range, ", invalid ", st%grid_invalid
        call check(abs(st%grid_range(1) - 111) < 1e-9 .and. abs(st%grid_range(2) - 468) < 1e-9 .and. &
                   st%grid_invalid == 0, "the section's range is the interior's (111 .. 468)")
        ! the same data, contiguous
        interior = density0(1:8, 1:6, 1:4)
        xc = x(1:9:2)
        yc = y(1:9:2)
        zc = z(1:9:2)
        radc = rad(1:9:2)
        wc = w(1:9:2)
        attrs = [insitu_attribute("w", wc)]
        r = insitu_set_grid(vis, interior, [0.0625d0, 0.0833d0, 0.125d0], [0.125d0, 0.1667d0, 0.25d0])
        r = insitu_set_particles(vis, xc, yc, zc, radius=radc, attributes=attrs)
        r = insitu_step(vis, 2, 0.5d0)
        call check(r == INSITU_OK, "step of contiguous copies: " // insitu_last_error(vis))
        a = file_bytes("fortran_sections/f_000001.exr")
        b = file_bytes("fortran_sections/f_000002.exr")
        call check(size(a) > 1000 .and. size(a) == size(b), "two frames of the same size")
        if (size(a) == size(b)) then
            ndiff = count(a /= b)
            print '(a, i0, a, i0, a)', "sections vs contiguous: ", ndiff, " of ", size(a), " bytes differ"
            call check(ndiff == 1, "the frames differ only in the step number (one byte)")
        end if
        ! interleaved positions as a section: pos(1:3, 1:9:2) of pos(4, 10)
        allocate(pos(4, 10))
        pos(1, :) = x
        pos(2, :) = y
        pos(3, :) = z
        pos(4, :) = -1d30
        attrs = [insitu_attribute("w", w(1:9:2))]
        r = insitu_set_grid(vis, density0(1:8, 1:6, 1:4), [0.0625d0, 0.0833d0, 0.125d0], [0.125d0, 0.1667d0, 0.25d0])
        r = insitu_set_particles_xyz(vis, pos(1:3, 1:9:2), radius=rad(1:9:2), attributes=attrs)
        call check(r == INSITU_OK, "set_particles_xyz of a section: " // insitu_last_error(vis))
        call scribble()
        r = insitu_step(vis, 3, 0.5d0)
        call check(r == INSITU_OK, "step of an xyz section: " // insitu_last_error(vis))
        b = file_bytes("fortran_sections/f_000003.exr")
        call check(size(a) == size(b), "the xyz section's frame has the size of the others")
        if (size(a) == size(b)) then
            ndiff = count(a /= b)
            print '(a, i0, a)', "xyz section vs contiguous: ", ndiff, " bytes differ"
            call check(ndiff == 1, "the xyz section's frame differs only in the step number")
        end if
        ! an attribute section with a negative step (copied into the attribute object) against
        ! its contiguous copy
        deallocate(attrs)
        allocate(attrs(1))
        attrs(1) = insitu_attribute("w", w(9:1:-2))
        r = insitu_set_grid(vis, interior, [0.0625d0, 0.0833d0, 0.125d0], [0.125d0, 0.1667d0, 0.25d0])
        r = insitu_set_particles(vis, xc, yc, zc, radius=radc, attributes=attrs)
        call scribble()
        r = insitu_step(vis, 4, 0.5d0)
        call check(r == INSITU_OK, "step of a reversed attribute section: " // insitu_last_error(vis))
        wc = w(9:1:-2)
        attrs(1) = insitu_attribute("w", wc)
        r = insitu_set_grid(vis, interior, [0.0625d0, 0.0833d0, 0.125d0], [0.125d0, 0.1667d0, 0.25d0])
        r = insitu_set_particles(vis, xc, yc, zc, radius=radc, attributes=attrs)
        r = insitu_step(vis, 5, 0.5d0)
        a = file_bytes("fortran_sections/f_000004.exr")
        b = file_bytes("fortran_sections/f_000005.exr")
        call check(size(a) > 1000 .and. size(a) == size(b), "reversed: two frames of the same size")
        if (size(a) == size(b)) then
            ndiff = count(a /= b)
            print '(a, i0, a)', "reversed attribute section vs contiguous: ", ndiff, " bytes differ"
            call check(ndiff == 1, "the reversed section's frame differs only in the step number")
        end if
        call insitu_destroy(vis)
    end subroutine

    ! allocations and frees between hand-over and step, as a simulation's own work does
    subroutine scribble()
        real(c_double), allocatable :: junk(:)
        integer :: m
        do m = 1, 8
            allocate(junk(1000 * m))
            junk = -7d0
            deallocate(junk)
        end do
    end subroutine

    subroutine render()
        type(c_ptr) :: vis
        integer(c_int) :: r
        real(c_float), allocatable, target :: rho(:,:,:), pos(:,:), w(:)
        real(c_double), target :: px(3), py(3), pz(3), rad(3)
        integer(c_int64_t), target :: ids(3) = [7_c_int64_t, 8_c_int64_t, 9_c_int64_t]
        type(insitu_attribute_f), allocatable, target :: attrs(:)
        type(insitu_step_stats_c) :: st
        type(c_funptr) :: log_fn
        character(len=*), parameter :: nl = new_line("a")
        integer :: i, j, k
        ! (through a variable: gfortran 12 would put c_funloc(on_log) of an actual argument in
        ! .rodata, a text relocation in a PIE)
        log_fn = c_funloc(on_log)
        r = insitu_create(vis, log=log_fn, log_level=INSITU_LOG_INFO, &
            params_text="[output]" // nl // "directory = " // &
            "fortran_api_frames" // nl // "pattern = f_{step}.exr" // nl // &
            "[camera c]" // nl // "position = 2, 1.5, 2.5" // nl // "look_at = 0.5, 0.5, 0.5" // nl // &
            "width = 32" // nl // "height = 24" // nl // "[grid]" // nl // "field = rho" // nl // &
            "[particles]" // nl // "color_by = w" // nl)
        call check(r == INSITU_OK, "create: " // insitu_last_error())
        if (r /= INSITU_OK) return
        ! the log callback (a bind(c) Fortran subroutine through c_funloc) hears the start-up line
        print '(a, i0, 2a)', "log calls after create: ", log_calls, ", last: ", trim(last_log)
        call check(log_calls > 0 .and. index(last_log, "insitu") > 0, "log callback called from C")
        allocate(rho(8, 6, 4), pos(3, 5), w(5))
        do k = 1, 4
            do j = 1, 6
                do i = 1, 8
                    rho(i, j, k) = real(i + 10 * j + 100 * k, c_float)
                end do
            end do
        end do
        do i = 1, 5
            pos(:, i) = [0.2 * i, 0.5, 0.5]
            w(i) = real(i, c_float)
        end do
        attrs = [insitu_attribute("w", w)]
        ! the grid's field name must match [grid] field
        r = insitu_set_grid(vis, rho, [0.0625d0, 0.0833d0, 0.125d0], [0.125d0, 0.1667d0, 0.25d0], name="nope")
        call check(r == INSITU_ERR_INVALID_ARGUMENT, "a wrong field name is refused")
        print '(2a)', "wrong name: ", insitu_last_error(vis)
        r = insitu_set_grid(vis, rho, [0.0625d0, 0.0833d0, 0.125d0], [0.125d0, 0.1667d0, 0.25d0], name="rho")
        call check(r == INSITU_OK, "set_grid r4: " // insitu_last_error(vis))
        r = insitu_set_particles_xyz(vis, pos, constant_radius=0.1d0, attributes=attrs)
        call check(r == INSITU_OK, "set_particles_xyz r4: " // insitu_last_error(vis))
        r = insitu_step(vis, 3_c_int64_t, 0.5d0)
        call check(r == INSITU_OK, "step: " // insitu_last_error(vis))
        r = insitu_get_step_stats(vis, st)
        print '(a, i0, a, i0, a, 2es12.4)', "stats: step ", st%step, ", frames ", st%frames_written, &
            ", grid range ", st%grid_range
        call check(st%step == 3 .and. st%frames_written == 1, "stats of the rendered step")
        call check(abs(st%grid_range(1) - 111) < 1e-9 .and. abs(st%grid_range(2) - 468) < 1e-9, &
                   "grid range = min/max of rho (x fastest: 1 + 10 + 100 .. 8 + 60 + 400)")
        ! three separate double arrays, per-particle radii and ids
        px = [0.3d0, 0.5d0, 0.7d0]
        py = 0.5d0
        pz = 0.5d0
        rad = 0.1d0
        r = insitu_set_grid(vis, rho, [0.0625d0, 0.0833d0, 0.125d0], [0.125d0, 0.1667d0, 0.25d0])
        r = insitu_set_particles(vis, px, py, pz, radius=rad, ids=ids, &
                                 attributes=[insitu_attribute_f :: ])
        call check(r == INSITU_OK, "set_particles r8 with ids")
        r = insitu_step(vis, 4, 0.6d0)
        call check(r /= INSITU_OK, "color_by w without an attribute w fails the step")
        print '(2a)', "missing attribute: ", insitu_last_error(vis)
        call insitu_destroy(vis)
        call check(.not. c_associated(vis), "destroy clears the handle")
    end subroutine


end program test_fortran_api
