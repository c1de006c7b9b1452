! consumer.f90 -- a Fortran program built against an installed insitu (install.fortran_consumer).
program consumer
    use insitu
    implicit none
    type(c_ptr) :: vis
    real(c_double), allocatable, target :: rho(:,:,:), x(:), y(:), z(:)
    integer :: step, ierr
    allocate(rho(16,16,16), x(100), y(100), z(100))
    call random_number(rho); call random_number(x); call random_number(y); call random_number(z)
    if (insitu_create(vis, params_path="sim.ini") /= INSITU_OK) print *, "no pictures: ", insitu_last_error()
    do step = 1, 4
        rho = rho * 0.99d0                                  ! advance(...)
        ierr = insitu_set_grid(vis, rho, origin=[0.5d0/16, 0.5d0/16, 0.5d0/16], spacing=[1d0/16, 1d0/16, 1d0/16])
        ierr = insitu_set_particles(vis, x, y, z, constant_radius=0.02d0)
        ierr = insitu_step(vis, step, 0.1d0 * step)         ! renders when the step is due
    end do
    call insitu_destroy(vis)
    deallocate(rho, x, y, z)
    print *, "consumer done, frames to frames/, insitu ", insitu_version()
end program consumer
