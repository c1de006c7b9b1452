! swirl.f90 -- a small Fortran simulation that takes pictures of itself with insitu (`use insitu`).
!
! A density blob and a ring of tracer particles are carried by a swirling flow in the unit cube:
! solid-body rotation about the vertical (y) axis through the box centre, with a gentle updraft
! in the middle and a downdraft at the rim. The gas obeys d(rho)/dt + div(rho v) = 0, solved with
! a conservative first-order upwind scheme on an n^3 grid (double precision, rho(nx,ny,nz), x
! fastest: handed to insitu as it is); the tracers move with the flow (midpoint rule, single
! precision, pos(3, np) interleaved) and carry their speed as an attribute.
!
! Usage: insitu_example_fortran PARAMS [STEPS] [--grid N] [--particles N] [--require-frames]
! Pictures are optional: if insitu fails, the run goes on and says so. With --require-frames the
! exit code is 1 when an insitu call failed or no frame was written.
program swirl
    use insitu
    implicit none
    integer, parameter :: dp = c_double, sp = c_float
    real(dp), parameter :: pi = 3.14159265358979323846_dp, omega = 2.0_dp
    character(len=1024) :: params, arg
    integer :: nsteps = 20, n = 32, np = 2000, i, j, k, step, stat, frames = 0, failures = 0
    logical :: require_frames = .false.
    real(dp), allocatable, target :: rho(:,:,:), flux(:,:,:)
    real(sp), allocatable, target :: pos(:,:), radius(:), speed(:)
    type(insitu_attribute_f), allocatable, target :: attrs(:)
    type(insitu_step_stats_c) :: stats
    type(c_ptr) :: vis
    real(dp) :: dx, dt, t, x(3), v(3), mid(3), mass0
    integer(c_int) :: r

    ! ------------------------------------------------------------ command line
    if (command_argument_count() < 1) then
        print '(a)', "usage: insitu_example_fortran PARAMS [STEPS] [--grid N] [--particles N] [--require-frames]"
        stop 2
    end if
    call get_command_argument(1, params)
    i = 2
    do while (i <= command_argument_count())
        call get_command_argument(i, arg)
        select case (trim(arg))
        case ("--grid")
            i = i + 1
            call get_command_argument(i, arg)
            read (arg, *, iostat=stat) n
        case ("--particles")
            i = i + 1
            call get_command_argument(i, arg)
            read (arg, *, iostat=stat) np
        case ("--require-frames")
            require_frames = .true.
            stat = 0
        case default
            read (arg, *, iostat=stat) nsteps
        end select
        if (stat /= 0 .or. n < 4 .or. np < 1 .or. nsteps < 0) then
            print '(2a)', "insitu_example_fortran: bad argument ", trim(arg)
            stop 2
        end if
        i = i + 1
    end do

    ! ------------------------------------------------------------ initial state
    allocate(rho(n, n, n), flux(n, n, n), pos(3, np), radius(np), speed(np))
    dx = 1.0_dp / n
    do k = 1, n
        do j = 1, n
            do i = 1, n
                x = ([i, j, k] - 0.5_dp) * dx
                rho(i, j, k) = 0.05_dp + exp(-sum((x - [0.68_dp, 0.5_dp, 0.5_dp])**2) / 0.012_dp)
            end do
        end do
    end do
    mass0 = sum(rho) * dx**3
    do i = 1, np
        ! a ring of tracers around the axis, a little ragged
        t = 2 * pi * (i - 1) / np
        pos(:, i) = real([0.5_dp + 0.3_dp * cos(t), 0.3_dp + 0.4_dp * modulo(i * 0.618034_dp, 1.0_dp), &
                          0.5_dp + 0.3_dp * sin(t)], sp)
        radius(i) = real(0.012_dp + 0.006_dp * modulo(i * 0.414214_dp, 1.0_dp), sp)
    end do
    attrs = [insitu_attribute("speed", speed)]
    dt = 0.4_dp * dx / (omega * 0.75_dp)

    r = insitu_create(vis, params_path=trim(params))
    if (r /= INSITU_OK) then
        print '(2a)', "insitu_example_fortran: no pictures: ", insitu_last_error()
        failures = failures + 1
    end if
    print '(a, a)', "insitu ", insitu_version()

    ! ------------------------------------------------------------ time loop
    t = 0
    do step = 1, nsteps
        call advect_gas()
        do i = 1, np
            call velocity(real(pos(:, i), dp), v)
            mid = pos(:, i) + 0.5_dp * dt * v
            call velocity(mid, v)
            pos(:, i) = real(pos(:, i) + dt * v, sp)
            speed(i) = real(norm2(v), sp)
        end do
        t = t + dt

        ! hand the state to insitu: borrowed until insitu_step returns
        r = insitu_set_grid(vis, rho, origin=[0.5_dp * dx, 0.5_dp * dx, 0.5_dp * dx], &
                            spacing=[dx, dx, dx], name="density")
        if (r == INSITU_OK) r = insitu_set_particles_xyz(vis, pos, radius=radius, attributes=attrs)
        if (r == INSITU_OK) r = insitu_step(vis, step, t)
        if (r /= INSITU_OK .and. c_associated(vis)) then
            print '(a, i0, 2a)', "insitu_example_fortran: step ", step, ": ", insitu_last_error(vis)
            failures = failures + 1
        else if (c_associated(vis)) then
            if (insitu_get_step_stats(vis, stats) == INSITU_OK) then
                if (stats%step == step) frames = frames + stats%frames_written
            end if
        end if
    end do
    call insitu_destroy(vis)
    print '(a, i0, a, es10.3)', "frames written: ", frames, " ; relative mass change ", &
        sum(rho) * dx**3 / mass0 - 1
    if (require_frames .and. (failures > 0 .or. frames == 0)) stop 1

contains

    ! The flow: rotation about the y axis through the centre, an updraft inside r < 0.25 and a
    ! downdraft outside, fading to zero normal velocity at the walls.
    subroutine velocity(p, u)
        real(dp), intent(in) :: p(3)
        real(dp), intent(out) :: u(3)
        real(dp) :: q(3), rr, wall
        q = p - 0.5_dp
        rr = sqrt(q(1)**2 + q(3)**2)
        wall = max(0.0_dp, 1 - (2 * max(abs(q(1)), abs(q(3))))**8)
        u(1) = -omega * q(3) * wall
        u(3) = omega * q(1) * wall
        u(2) = 0.3_dp * cos(2 * pi * rr) * sin(pi * (q(2) + 0.5_dp)) * wall
    end subroutine

    ! Conservative first-order upwind fluxes through every cell face; closed walls.
    subroutine advect_gas()
        integer :: a, ii, jj, kk, off(3), c(3)
        real(dp) :: face(3), u(3), un
        do a = 1, 3
            off = 0
            off(a) = 1
            flux = 0
            ! flux(c): through the low face of cell c; 0 at the wall before cell 1
            do kk = 1, n
                do jj = 1, n
                    do ii = 1, n
                        c = [ii, jj, kk]
                        if (c(a) == 1) cycle
                        face = (c - 0.5_dp) * dx
                        face(a) = face(a) - 0.5_dp * dx
                        call velocity(face, u)
                        un = u(a)
                        if (un > 0) then
                            flux(ii, jj, kk) = un * rho(ii - off(1), jj - off(2), kk - off(3))
                        else
                            flux(ii, jj, kk) = un * rho(ii, jj, kk)
                        end if
                    end do
                end do
            end do
            ! cell c loses its high face's flux (flux(c + off), 0 at the wall), gains its low face's
            do kk = 1, n
                do jj = 1, n
                    do ii = 1, n
                        rho(ii, jj, kk) = rho(ii, jj, kk) - dt / dx * &
                            (high(ii, jj, kk, a) - flux(ii, jj, kk))
                    end do
                end do
            end do
        end do
    end subroutine

    real(dp) function high(ii, jj, kk, a)
        integer, intent(in) :: ii, jj, kk, a
        integer :: c(3)
        c = [ii, jj, kk]
        c(a) = c(a) + 1
        if (c(a) > n) then
            high = 0
        else
            high = flux(c(1), c(2), c(3))
        end if
    end function

end program swirl
