/*
 * insitu_vtk.h -- hand VTK data objects to insitu (C++ over the public C API, insitu.h).
 *
 * How to use (a simulation, or a tool, that already holds its data in VTK objects):
 *   insitu::vtk::Bridge bridge(ctx);                   // ctx from insitu_create
 *   bridge.set_grid(image, "density");                 // vtkImageData, a named array
 *   bridge.set_particles(poly, "radius", {"speed"});   // vtkPolyData, radius + attributes
 *   bridge.step(step, time);                           // insitu_step, then lets go
 *
 * Copies: float and double arrays with VTK's standard (array-of-structures) memory layout are
 * handed over as they are, without a copy. Any other numeric type (int8 ... uint64), or an
 * array with another memory layout, is converted to a double copy that the bridge owns until
 * the next step. copied_bytes() says how much was copied since the last step.
 *
 * Lifetime: the bridge keeps a reference (vtkSmartPointer) to every data object it was given
 * until step() returns, so the arrays insitu borrows stay alive even if the caller drops its
 * own references; the caller must still not change the arrays' values before step() returns.
 *
 * Errors: every call returns an insitu_result. Problems the bridge finds itself (no such array,
 * several components, a rotated image) give INSITU_ERR_INVALID_ARGUMENT with last_error()
 * saying what; errors from insitu itself are reported by insitu_last_error(ctx) and copied into
 * last_error(). Nothing throws, aborts or prints.
 *
 * Threads: as the context: one thread at a time.
 */
#ifndef INSITU_VTK_H
#define INSITU_VTK_H

#include <insitu.h>

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

class vtkImageData;
class vtkPolyData;
class vtkDataArray;
class vtkObject;

namespace insitu {
namespace vtk {

/* Where set_grid takes the scalars from. */
enum class Association {
    Auto,   /* point data if the image has the array there, else cell data */
    Points, /* point data: sample (i,j,k) at origin + (extent_min + (i,j,k)) * spacing */
    Cells   /* cell data: cell (i,j,k) centred half a spacing further, dims - 1 cells per axis */
};

class Bridge {
public:
    /* ctx is borrowed: it must outlive the bridge. A NULL ctx is accepted (every call then
     * returns INSITU_ERR_INVALID_ARGUMENT), matching the C API's "the run goes on". */
    explicit Bridge(insitu_context *ctx);
    ~Bridge();
    Bridge(const Bridge &) = delete;
    Bridge &operator=(const Bridge &) = delete;

    /* Hands over one scalar array of `image`: `array` names it (NULL or "": the active scalars
     * of the chosen association). The grid's name for [grid] field is the array's name.
     * The image must have at least one sample per axis (Cells: two points), a positive
     * spacing and an identity direction matrix. */
    insitu_result set_grid(vtkImageData *image, const char *array = nullptr,
                           Association where = Association::Auto);

    /* Hands over the points of `poly` as particles (its cells are ignored).
     *   radius_array    point-data array of per-point radii (NULL or "": constant_radius)
     *   constant_radius radius of every point when there is no radius array (> 0)
     *   attributes      point-data arrays handed over as attributes, by name; empty: every
     *                   one-component point-data array except the radius array.
     * The point coordinates are handed over without a copy when vtkPoints holds float or
     * double (it always does unless built otherwise). */
    insitu_result set_particles(vtkPolyData *poly, const char *radius_array = nullptr,
                                double constant_radius = 0.0,
                                const std::vector<std::string> &attributes = {});

    /* insitu_step(ctx, step, time), then drops the references and copies held since the last
     * step. */
    insitu_result step(int64_t step, double time);

    /* Bytes of array data copied (type conversion) since the last step. */
    size_t copied_bytes() const;
    /* The last error, "" if none. */
    const char *last_error() const;

private:
    struct State;
    std::unique_ptr<State> s_;
};

} // namespace vtk
} // namespace insitu

#endif
