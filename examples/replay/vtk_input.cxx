// vtk_input.cxx -- VTK files into insitu through the VTK adapter (see vtk_input.h).
#include "vtk_input.h"

#include "insitu_vtk.h"
#include "readers.h"

#include <vtkDataSetReader.h>
#include <vtkDoubleArray.h>
#include <vtkImageData.h>
#include <vtkNew.h>
#include <vtkPointData.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkSmartPointer.h>
#include <vtkXMLImageDataReader.h>
#include <vtkXMLPolyDataReader.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

static bool ends_with(const std::string &s, const char *suffix)
{
    size_t n = std::strlen(suffix);
    return s.size() >= n && s.compare(s.size() - n, n, suffix) == 0;
}

static int fail(char *err, size_t errlen, const std::string &msg)
{
    std::snprintf(err, errlen, "%s", msg.c_str());
    return -1;
}

extern "C" int replay_vtk_run(insitu_context *ctx, const replay_vtk_request *rq, replay_vtk_info *info,
                              double *step_ms, char *err, size_t errlen)
{
    *info = replay_vtk_info{};
    std::string path = rq->path;
    vtkSmartPointer<vtkDataObject> data;
    // VTK's readers report problems through their error code (and VTK's output window).
    if (ends_with(path, ".vti")) {
        vtkNew<vtkXMLImageDataReader> r;
        if (!r->CanReadFile(path.c_str()))
            return fail(err, errlen, path + ": not a VTK XML ImageData file");
        r->SetFileName(path.c_str());
        r->Update();
        if (r->GetErrorCode())
            return fail(err, errlen, path + ": VTK's reader failed");
        data = r->GetOutput();
    } else if (ends_with(path, ".vtp")) {
        vtkNew<vtkXMLPolyDataReader> r;
        if (!r->CanReadFile(path.c_str()))
            return fail(err, errlen, path + ": not a VTK XML PolyData file");
        r->SetFileName(path.c_str());
        r->Update();
        if (r->GetErrorCode())
            return fail(err, errlen, path + ": VTK's reader failed");
        data = r->GetOutput();
    } else {
        vtkNew<vtkDataSetReader> r;
        r->SetFileName(path.c_str());
        r->ReadAllScalarsOn();
        r->Update();
        if (r->GetErrorCode() || !r->GetOutput())
            return fail(err, errlen, path + ": not a legacy VTK file VTK can read");
        data = r->GetOutput();
    }

    insitu::vtk::Bridge bridge(ctx);
    vtkImageData *image = vtkImageData::SafeDownCast(data);
    vtkPolyData *poly = vtkPolyData::SafeDownCast(data);
    if (!image && !poly)
        return fail(err, errlen, path + ": holds a " + data->GetClassName() +
                                     "; insitu_replay reads image data (grids) and poly data (points)");

    // Radii for poly data: an array from the file, the k-th neighbour distance, or a constant.
    std::string radius_name;
    double constant = 0;
    if (poly) {
        vtkPoints *pts = poly->GetPoints();
        size_t n = pts ? (size_t)pts->GetNumberOfPoints() : 0;
        if (n == 0)
            return fail(err, errlen, path + ": the poly data has no points");
        std::string want = rq->radius_array && *rq->radius_array ? rq->radius_array : "radius";
        bool have = poly->GetPointData()->GetArray(want.c_str()) != nullptr;
        int mode = rq->radius_mode;
        if (mode == REPLAY_RADIUS_AUTO)
            mode = have ? REPLAY_RADIUS_FILE : REPLAY_RADIUS_KNN;
        std::vector<double> pos;
        if (mode != REPLAY_RADIUS_FILE) {
            pos.resize(3 * n);
            for (size_t i = 0; i < n; ++i)
                pts->GetPoint((vtkIdType)i, &pos[3 * i]);
        }
        if (mode == REPLAY_RADIUS_FILE) {
            if (!have)
                return fail(err, errlen, path + ": no point-data array '" + want + "' for the radii");
            radius_name = want;
            std::snprintf(info->radii, sizeof info->radii, "file array '%s'", want.c_str());
        } else if (mode == REPLAY_RADIUS_KNN) {
            vtkNew<vtkDoubleArray> r;
            r->SetName("insitu_replay_knn_radius");
            r->SetNumberOfTuples((vtkIdType)n);
            if (replay_knn_radii(pos.data(), n, rq->knn, r->GetPointer(0), err, errlen))
                return -1;
            poly->GetPointData()->AddArray(r);
            radius_name = r->GetName();
            std::snprintf(info->radii, sizeof info->radii, "knn k=%d", rq->knn);
        } else {
            constant = rq->constant_radius > 0 ? rq->constant_radius
                                               : replay_default_constant_radius(pos.data(), n);
            std::snprintf(info->radii, sizeof info->radii, "constant %g", constant);
        }
        info->particles = n;
    }

    for (int rep = 0; rep < rq->repeat; ++rep) {
        insitu_result r = INSITU_OK;
        if (image) {
            r = bridge.set_grid(image, rq->field);
            if (r == INSITU_OK) {
                int ext[6];
                image->GetExtent(ext);
                vtkDataArray *a = rq->field && *rq->field ? nullptr : image->GetPointData()->GetScalars();
                info->has_grid = 1;
                for (int d = 0; d < 3; ++d)
                    info->dims[d] = (int64_t)ext[2 * d + 1] - ext[2 * d] + 1;
                std::snprintf(info->field, sizeof info->field, "%s",
                              rq->field && *rq->field ? rq->field : a && a->GetName() ? a->GetName() : "");
            }
        } else {
            r = bridge.set_particles(poly, radius_name.empty() ? nullptr : radius_name.c_str(), constant);
        }
        if (r != INSITU_OK)
            return fail(err, errlen, path + ": " + bridge.last_error());
        info->copied_bytes = bridge.copied_bytes();
        auto t0 = std::chrono::steady_clock::now();
        r = bridge.step(rq->step, (double)rq->step);
        auto t1 = std::chrono::steady_clock::now();
        step_ms[rep] = std::chrono::duration<double, std::milli>(t1 - t0).count();
        if (r != INSITU_OK)
            return fail(err, errlen, path + ": step " + std::to_string(rq->step) + ": " + bridge.last_error());
    }
    return 0;
}
