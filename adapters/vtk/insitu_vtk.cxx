// insitu_vtk.cxx -- VTK data objects into insitu's C API (see insitu_vtk.h).
#include "insitu_vtk.h"

#include <vtkAOSDataArrayTemplate.h>
#include <vtkCellData.h>
#include <vtkDataArray.h>
#include <vtkImageData.h>
#include <vtkMatrix3x3.h>
#include <vtkPointData.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkSmartPointer.h>
#include <vtkType.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <new>

namespace insitu {
namespace vtk {

struct Bridge::State {
    insitu_context *ctx = nullptr;
    std::string error;
    size_t copied = 0;
    // Everything insitu borrows until the next step.
    std::vector<vtkSmartPointer<vtkObject>> held;
    std::vector<std::unique_ptr<double[]>> copies;
    std::vector<std::string> names;          // attribute names (stable c_str until step)
    std::vector<insitu_attribute> attrs;
    std::string grid_name;

    insitu_result bad(const std::string &msg)
    {
        error = msg;
        return INSITU_ERR_INVALID_ARGUMENT;
    }
    insitu_result from_insitu(insitu_result r)
    {
        if (r != INSITU_OK)
            error = insitu_last_error(ctx);
        return r;
    }
    void release()
    {
        held.clear();
        copies.clear();
        names.clear();
        attrs.clear();
        copied = 0;
    }

    // A one-component array as (dtype, pointer): the array's own memory when it is float or
    // double in the standard layout, else a double copy owned here. nullptr on failure.
    const void *view(vtkDataArray *a, insitu_dtype *dtype, const char *what)
    {
        if (a->GetNumberOfComponents() != 1) {
            error = std::string(what) + " '" + (a->GetName() ? a->GetName() : "") + "' has " +
                    std::to_string(a->GetNumberOfComponents()) + " components, want 1";
            return nullptr;
        }
        if (a->HasStandardMemoryLayout() && a->GetDataType() == VTK_FLOAT) {
            *dtype = INSITU_FLOAT32;
            return a->GetVoidPointer(0);
        }
        if (a->HasStandardMemoryLayout() && a->GetDataType() == VTK_DOUBLE) {
            *dtype = INSITU_FLOAT64;
            return a->GetVoidPointer(0);
        }
        vtkIdType n = a->GetNumberOfTuples();
        std::unique_ptr<double[]> c(new (std::nothrow) double[n > 0 ? n : 1]);
        if (!c) {
            error = std::string("out of memory converting ") + what;
            return nullptr;
        }
        for (vtkIdType i = 0; i < n; ++i)
            c[i] = a->GetComponent(i, 0);
        copied += (size_t)n * sizeof(double);
        *dtype = INSITU_FLOAT64;
        copies.push_back(std::move(c));
        return copies.back().get();
    }
};

Bridge::Bridge(insitu_context *ctx) : s_(new State) { s_->ctx = ctx; }
Bridge::~Bridge() = default;

size_t Bridge::copied_bytes() const { return s_->copied; }
const char *Bridge::last_error() const { return s_->error.c_str(); }

insitu_result Bridge::set_grid(vtkImageData *image, const char *array, Association where)
{
    State &s = *s_;
    s.error.clear();
    if (!s.ctx)
        return s.bad("set_grid: no insitu context");
    if (!image)
        return s.bad("set_grid: image is NULL");
    vtkDataArray *a = nullptr;
    bool cells = false;
    bool named = array && *array;
    if (where != Association::Cells) {
        a = named ? image->GetPointData()->GetArray(array) : image->GetPointData()->GetScalars();
    }
    if (!a && where != Association::Points) {
        a = named ? image->GetCellData()->GetArray(array) : image->GetCellData()->GetScalars();
        cells = a != nullptr;
    }
    if (!a)
        return s.bad(std::string("set_grid: the image has no ") +
                     (named ? std::string("array '") + array + "'" : std::string("active scalars")) +
                     (where == Association::Points ? " in its point data"
                      : where == Association::Cells ? " in its cell data"
                                                    : " in its point or cell data"));
    const double *dir = image->GetDirectionMatrix()->GetData();
    for (int i = 0; i < 9; ++i)
        if (dir[i] != (i % 4 == 0 ? 1.0 : 0.0))
            return s.bad("set_grid: the image has a rotated direction matrix; insitu grids are "
                         "axis-aligned");
    int ext[6];
    image->GetExtent(ext);
    double origin[3], spacing[3];
    image->GetOrigin(origin);
    image->GetSpacing(spacing);
    insitu_grid g = {};
    for (int d = 0; d < 3; ++d) {
        int64_t points = (int64_t)ext[2 * d + 1] - ext[2 * d] + 1;
        g.dims[d] = cells ? (points > 1 ? points - 1 : 1) : points;
        if (points < (cells ? 2 : 1))
            return s.bad(std::string("set_grid: the image's extent holds no ") +
                         (cells ? "cell" : "point") + " on axis " + std::to_string(d));
        g.spacing[d] = spacing[d];
        // Point data sits on the points; a cell value at its cell's centre.
        g.origin[d] = origin[d] + (ext[2 * d] + (cells ? 0.5 : 0.0)) * spacing[d];
        if (!(spacing[d] > 0))
            return s.bad("set_grid: spacing " + std::to_string(spacing[d]) + " on axis " +
                         std::to_string(d) + ", want > 0");
    }
    if (a->GetNumberOfTuples() != g.dims[0] * g.dims[1] * g.dims[2])
        return s.bad("set_grid: array '" + std::string(a->GetName() ? a->GetName() : "") + "' has " +
                     std::to_string(a->GetNumberOfTuples()) + " values for " +
                     std::to_string(g.dims[0] * g.dims[1] * g.dims[2]) + " samples");
    g.values = s.view(a, &g.dtype, "grid array");
    if (!g.values)
        return INSITU_ERR_INVALID_ARGUMENT;
    s.grid_name = a->GetName() ? a->GetName() : "";
    g.name = s.grid_name.empty() ? nullptr : s.grid_name.c_str();
    s.held.emplace_back(image);
    return s.from_insitu(insitu_set_grid(s.ctx, &g));
}

insitu_result Bridge::set_particles(vtkPolyData *poly, const char *radius_array, double constant_radius,
                                    const std::vector<std::string> &attributes)
{
    State &s = *s_;
    s.error.clear();
    if (!s.ctx)
        return s.bad("set_particles: no insitu context");
    if (!poly)
        return s.bad("set_particles: poly is NULL");
    vtkPoints *pts = poly->GetPoints();
    if (!pts || pts->GetNumberOfPoints() == 0)
        return s.bad("set_particles: the poly data has no points");
    insitu_particles p = {};
    p.count = (size_t)pts->GetNumberOfPoints();
    vtkDataArray *xyz = pts->GetData();
    if (xyz->HasStandardMemoryLayout() && xyz->GetNumberOfComponents() == 3 &&
        (xyz->GetDataType() == VTK_FLOAT || xyz->GetDataType() == VTK_DOUBLE)) {
        p.position_dtype = xyz->GetDataType() == VTK_FLOAT ? INSITU_FLOAT32 : INSITU_FLOAT64;
        p.xyz = xyz->GetVoidPointer(0);
    } else {
        std::unique_ptr<double[]> c(new (std::nothrow) double[3 * p.count]);
        if (!c)
            return s.bad("set_particles: out of memory converting the points");
        for (size_t i = 0; i < p.count; ++i)
            pts->GetPoint((vtkIdType)i, &c[3 * i]);
        s.copied += 3 * p.count * sizeof(double);
        p.position_dtype = INSITU_FLOAT64;
        p.xyz = c.get();
        s.copies.push_back(std::move(c));
    }
    vtkPointData *pd = poly->GetPointData();
    std::string rname = radius_array ? radius_array : "";
    if (!rname.empty()) {
        vtkDataArray *r = pd->GetArray(rname.c_str());
        if (!r)
            return s.bad("set_particles: no point-data array '" + rname + "' for the radii");
        if (r->GetNumberOfTuples() != (vtkIdType)p.count)
            return s.bad("set_particles: radius array '" + rname + "' has " +
                         std::to_string(r->GetNumberOfTuples()) + " values for " +
                         std::to_string(p.count) + " points");
        p.radius = s.view(r, &p.radius_dtype, "radius array");
        if (!p.radius)
            return INSITU_ERR_INVALID_ARGUMENT;
    } else {
        if (!(constant_radius > 0) || !std::isfinite(constant_radius))
            return s.bad("set_particles: no radius array and constant_radius " +
                         std::to_string(constant_radius) + ", want > 0");
        p.constant_radius = constant_radius;
    }
    std::vector<vtkDataArray *> chosen;
    if (attributes.empty()) {
        for (int i = 0; i < pd->GetNumberOfArrays(); ++i) {
            vtkDataArray *a = pd->GetArray(i);
            if (a && a->GetName() && a->GetNumberOfComponents() == 1 && rname != a->GetName() &&
                a->GetNumberOfTuples() == (vtkIdType)p.count)
                chosen.push_back(a);
        }
    } else {
        for (const std::string &n : attributes) {
            vtkDataArray *a = pd->GetArray(n.c_str());
            if (!a)
                return s.bad("set_particles: no point-data array '" + n + "'");
            if (a->GetNumberOfTuples() != (vtkIdType)p.count)
                return s.bad("set_particles: array '" + n + "' has " +
                             std::to_string(a->GetNumberOfTuples()) + " values for " +
                             std::to_string(p.count) + " points");
            chosen.push_back(a);
        }
    }
    s.names.clear();
    s.names.reserve(chosen.size());
    s.attrs.clear();
    for (vtkDataArray *a : chosen) {
        insitu_attribute at = {};
        at.values = s.view(a, &at.dtype, "attribute");
        if (!at.values)
            return INSITU_ERR_INVALID_ARGUMENT;
        s.names.emplace_back(a->GetName());
        s.attrs.push_back(at);
    }
    for (size_t i = 0; i < s.attrs.size(); ++i)
        s.attrs[i].name = s.names[i].c_str();
    p.attribute_count = s.attrs.size();
    p.attributes = s.attrs.empty() ? nullptr : s.attrs.data();
    s.held.emplace_back(poly);
    return s.from_insitu(insitu_set_particles(s.ctx, &p));
}

insitu_result Bridge::step(int64_t step, double time)
{
    State &s = *s_;
    s.error.clear();
    if (!s.ctx) {
        s.release();
        return s.bad("step: no insitu context");
    }
    insitu_result r = s.from_insitu(insitu_step(s.ctx, step, time));
    s.release();
    return r;
}

} // namespace vtk
} // namespace insitu
