// test_vtk_adapter.cxx -- the VTK adapter (adapters/vtk): vtkImageData and vtkPolyData built in
// memory, rendered through the adapter, against the same data handed over directly through the
// C API in the same context (the next step, same camera). The two frames must be identical
// (max |diff| <= 1e-6 on every channel: the same values reach the same renderer), and float
// or double arrays must not be copied.
#include "check.h"
#include "insitu_vtk.h"
extern "C" {
// C declarations without extern "C" of their own
#include "util.h"
#include "exr_read.h"
}

#include <vtkDoubleArray.h>
#include <vtkFloatArray.h>
#include <vtkImageData.h>
#include <vtkIntArray.h>
#include <vtkNew.h>
#include <vtkPointData.h>
#include <vtkCellData.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkUnsignedCharArray.h>

#include <cmath>
#include <string>
#include <unistd.h>
#include <vector>

static std::string case_dir(const char *name)
{
    return std::string(INSITU_TEST_TMP) + "/vtk_" + name + "_" + std::to_string((long)getpid());
}

static std::string params(const std::string &dir, const char *extra_particles)
{
    return "[output]\ndirectory = " + dir + "\npattern = f_{step}.exr\npixel_type = float\n"
           "layers = grid points\n"
           "[camera c]\nposition = 2.0, 1.4, 2.6\nlook_at = 0.5, 0.5, 0.5\nwidth = 48\nheight = 40\n"
           "[grid]\ncolormap = viridis\nopacity = 0:0, 1:4\n"
           "[particles]\nsigma = 20\n" + std::string(extra_particles) +
           "[render]\nquality = balanced\n";
}

static insitu_context *create(const std::string &text)
{
    insitu_desc d = {};
    d.params_text = text.c_str();
    insitu_context *ctx = nullptr;
    if (insitu_create(&d, &ctx) != INSITU_OK) {
        fprintf(stderr, "insitu_create: %s\n", insitu_last_error(nullptr));
        exit(1);
    }
    return ctx;
}

// max |a - b| over every channel of two frames (NaN if they cannot be compared).
static double frame_diff(const std::string &a, const std::string &b, double *alpha_max)
{
    insitu__exr_readback ra, rb;
    insitu__msg m = {{0}};
    if (insitu__exr_read(a.c_str(), &ra, &m) != INSITU_OK) {
        fprintf(stderr, "%s: %s\n", a.c_str(), m.text);
        return NAN;
    }
    if (insitu__exr_read(b.c_str(), &rb, &m) != INSITU_OK) {
        fprintf(stderr, "%s: %s\n", b.c_str(), m.text);
        insitu__exr_readback_free(&ra);
        return NAN;
    }
    double worst = 0;
    if (ra.channel_count != rb.channel_count || ra.width != rb.width || ra.height != rb.height)
        worst = NAN;
    size_t n = (size_t)ra.width * ra.height;
    *alpha_max = 0;
    for (int c = 0; c < ra.channel_count && !std::isnan(worst); ++c) {
        const float *x = ra.channel_data[c], *y = insitu__exr_find(&rb, ra.channel_names[c]);
        if (!y) {
            worst = NAN;
            break;
        }
        for (size_t i = 0; i < n; ++i) {
            worst = std::fmax(worst, std::fabs((double)x[i] - y[i]));
            if (std::string(ra.channel_names[c]) == "A")
                *alpha_max = std::fmax(*alpha_max, x[i]);
        }
    }
    insitu__exr_readback_free(&ra);
    insitu__exr_readback_free(&rb);
    return worst;
}

// A blob on an image of 20 x 18 x 16 points whose extent starts at (2, 1, 3).
struct blob {
    int ext[6] = {2, 21, 1, 18, 3, 18};
    double origin[3] = {0.05, 0.1, 0.0};
    double spacing[3] = {0.045, 0.05, 0.055};
    double value(int i, int j, int k) const
    {
        double x = origin[0] + i * spacing[0] - 0.5, y = origin[1] + j * spacing[1] - 0.5,
               z = origin[2] + k * spacing[2] - 0.5;
        return std::exp(-(x * x + y * y + z * z) / 0.05);
    }
};

// A few particles with radii and an integer attribute.
struct cloud {
    std::vector<double> xyz, r;
    std::vector<int> tag;
    cloud()
    {
        for (int i = 0; i < 40; ++i) {
            double a = 0.7 * i;
            xyz.push_back(0.5 + 0.35 * std::cos(a));
            xyz.push_back(0.2 + 0.015 * i);
            xyz.push_back(0.5 + 0.35 * std::sin(a));
            r.push_back(0.04 + 0.001 * i);
            tag.push_back(i % 5);
        }
    }
};

static vtkNew<vtkPolyData> make_poly(const cloud &c, bool float_points)
{
    vtkNew<vtkPolyData> poly;
    vtkNew<vtkPoints> pts;
    pts->SetDataTypeToDouble();
    if (float_points)
        pts->SetDataTypeToFloat();
    for (size_t i = 0; i < c.r.size(); ++i)
        pts->InsertNextPoint(c.xyz[3 * i], c.xyz[3 * i + 1], c.xyz[3 * i + 2]);
    poly->SetPoints(pts);
    vtkNew<vtkDoubleArray> r;
    r->SetName("radius");
    vtkNew<vtkIntArray> tag;
    tag->SetName("tag");
    for (size_t i = 0; i < c.r.size(); ++i) {
        r->InsertNextValue(c.r[i]);
        tag->InsertNextValue(c.tag[i]);
    }
    poly->GetPointData()->AddArray(r);
    poly->GetPointData()->AddArray(tag);
    return poly;
}

// Points the C API way, from the same cloud (positions as the vtkPoints hold them).
static insitu_result direct_particles(insitu_context *ctx, const cloud &c, bool float_points,
                                      std::vector<float> &fpos, std::vector<double> &tagd,
                                      insitu_attribute *attr)
{
    insitu_particles p = {};
    p.count = c.r.size();
    if (float_points) {
        fpos.assign(c.xyz.begin(), c.xyz.end());
        p.position_dtype = INSITU_FLOAT32;
        p.xyz = fpos.data();
    } else {
        p.position_dtype = INSITU_FLOAT64;
        p.xyz = c.xyz.data();
    }
    p.radius_dtype = INSITU_FLOAT64;
    p.radius = c.r.data();
    tagd.assign(c.tag.begin(), c.tag.end());
    attr->name = "tag";
    attr->dtype = INSITU_FLOAT64;
    attr->values = tagd.data();
    attr->stride = 0;
    p.attribute_count = 1;
    p.attributes = attr;
    return insitu_set_particles(ctx, &p);
}

// Renders step 0 through the adapter and step 1 directly, then compares.
static void compare_steps(const std::string &dir, const char *label)
{
    double amax = 0;
    double d = frame_diff(dir + "/f_000000.exr", dir + "/f_000001.exr", &amax);
    printf("%s: adapter vs C API: max |diff| %.3g over every channel (tolerance 1e-6), max A %.3f\n",
           label, d, amax);
    CHECK_LE(d, 1e-6);
    CHECK(amax > 0.05);  // something was drawn
}

static void image_point_float(void)
{
    std::string dir = case_dir("point_float");
    insitu_context *ctx = create(params(dir, "color_by = tag\n"));
    blob b;
    cloud c;
    vtkNew<vtkImageData> img;
    img->SetExtent(b.ext);
    img->SetOrigin(b.origin);
    img->SetSpacing(b.spacing);
    vtkNew<vtkFloatArray> a;
    a->SetName("density");
    std::vector<float> direct;
    for (int k = b.ext[4]; k <= b.ext[5]; ++k)
        for (int j = b.ext[2]; j <= b.ext[3]; ++j)
            for (int i = b.ext[0]; i <= b.ext[1]; ++i) {
                a->InsertNextValue((float)b.value(i, j, k));
                direct.push_back((float)b.value(i, j, k));
            }
    img->GetPointData()->SetScalars(a);
    vtkNew<vtkPolyData> poly = make_poly(c, true);

    insitu::vtk::Bridge bridge(ctx);
    CHECK_EQ_INT(bridge.set_grid(img, "density"), INSITU_OK);
    CHECK_EQ_INT(bridge.set_particles(poly, "radius", 0, {"tag"}), INSITU_OK);
    // float grid and float points and double radii go through as they are; only the int
    // attribute is converted (40 doubles).
    printf("copied bytes: %zu (want %zu: the int attribute only)\n", bridge.copied_bytes(), 40 * sizeof(double));
    CHECK_EQ_INT(bridge.copied_bytes(), 40 * sizeof(double));
    CHECK_MSG(bridge.step(0, 0.0) == INSITU_OK, "%s", bridge.last_error());

    insitu_grid g = {};
    for (int d = 0; d < 3; ++d) {
        g.dims[d] = b.ext[2 * d + 1] - b.ext[2 * d] + 1;
        g.origin[d] = b.origin[d] + b.ext[2 * d] * b.spacing[d];
        g.spacing[d] = b.spacing[d];
    }
    g.dtype = INSITU_FLOAT32;
    g.values = direct.data();
    g.name = "density";
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    std::vector<float> fpos;
    std::vector<double> tagd;
    insitu_attribute attr;
    CHECK_EQ_INT(direct_particles(ctx, c, true, fpos, tagd, &attr), INSITU_OK);
    CHECK_MSG(insitu_step(ctx, 1, 0.0) == INSITU_OK, "%s", insitu_last_error(ctx));
    insitu_destroy(&ctx);
    compare_steps(dir, "float point scalars, float points");
}

static void image_cell_uint8(void)
{
    std::string dir = case_dir("cell_uint8");
    insitu_context *ctx = create(params(dir, ""));
    blob b;
    cloud c;
    vtkNew<vtkImageData> img;
    img->SetExtent(b.ext);
    img->SetOrigin(b.origin);
    img->SetSpacing(b.spacing);
    vtkNew<vtkUnsignedCharArray> a;
    a->SetName("rho8");
    std::vector<double> direct;
    for (int k = b.ext[4]; k < b.ext[5]; ++k)
        for (int j = b.ext[2]; j < b.ext[3]; ++j)
            for (int i = b.ext[0]; i < b.ext[1]; ++i) {
                unsigned char v = (unsigned char)std::lround(255 * b.value(i, j, k));
                a->InsertNextValue(v);
                direct.push_back(v);
            }
    img->GetCellData()->SetScalars(a);
    vtkNew<vtkPolyData> poly = make_poly(c, false);

    insitu::vtk::Bridge bridge(ctx);
    CHECK_MSG(bridge.set_grid(img, "rho8") == INSITU_OK, "%s", bridge.last_error());
    CHECK_EQ_INT(bridge.set_particles(poly, "radius"), INSITU_OK);
    size_t cells = direct.size();
    // the uint8 grid is converted; the int "tag" attribute too (every 1-component array)
    printf("copied bytes: %zu (want %zu)\n", bridge.copied_bytes(), (cells + 40) * sizeof(double));
    CHECK_EQ_INT(bridge.copied_bytes(), (cells + 40) * sizeof(double));
    CHECK_MSG(bridge.step(0, 0.0) == INSITU_OK, "%s", bridge.last_error());

    insitu_grid g = {};
    for (int d = 0; d < 3; ++d) {
        g.dims[d] = b.ext[2 * d + 1] - b.ext[2 * d];
        g.origin[d] = b.origin[d] + (b.ext[2 * d] + 0.5) * b.spacing[d];
        g.spacing[d] = b.spacing[d];
    }
    g.dtype = INSITU_FLOAT64;
    g.values = direct.data();
    CHECK_EQ_INT(insitu_set_grid(ctx, &g), INSITU_OK);
    std::vector<float> fpos;
    std::vector<double> tagd;
    insitu_attribute attr;
    CHECK_EQ_INT(direct_particles(ctx, c, false, fpos, tagd, &attr), INSITU_OK);
    CHECK_MSG(insitu_step(ctx, 1, 0.0) == INSITU_OK, "%s", insitu_last_error(ctx));
    insitu_destroy(&ctx);
    compare_steps(dir, "uint8 cell scalars, double points");
}

static void bad_inputs(void)
{
    std::string dir = case_dir("bad");
    insitu_context *ctx = create(params(dir, ""));
    insitu::vtk::Bridge bridge(ctx);
    vtkNew<vtkImageData> img;
    img->SetDimensions(4, 4, 4);
    vtkNew<vtkFloatArray> v3;
    v3->SetName("velocity");
    v3->SetNumberOfComponents(3);
    v3->SetNumberOfTuples(64);
    v3->Fill(1.0);
    img->GetPointData()->AddArray(v3);
    CHECK_EQ_INT(bridge.set_grid(img, "nope"), INSITU_ERR_INVALID_ARGUMENT);
    printf("missing array: %s\n", bridge.last_error());
    CHECK(std::string(bridge.last_error()).find("nope") != std::string::npos);
    CHECK_EQ_INT(bridge.set_grid(img, "velocity"), INSITU_ERR_INVALID_ARGUMENT);
    printf("3 components: %s\n", bridge.last_error());
    CHECK(std::string(bridge.last_error()).find("3 components") != std::string::npos);
    CHECK_EQ_INT(bridge.set_grid(nullptr), INSITU_ERR_INVALID_ARGUMENT);
    vtkNew<vtkFloatArray> s;
    s->SetName("s");
    s->SetNumberOfTuples(64);
    s->Fill(1.0);
    img->GetPointData()->SetScalars(s);
    img->SetDirectionMatrix(0, 1, 0, -1, 0, 0, 0, 0, 1);
    CHECK_EQ_INT(bridge.set_grid(img), INSITU_ERR_INVALID_ARGUMENT);
    printf("rotated: %s\n", bridge.last_error());
    vtkNew<vtkPolyData> empty;
    CHECK_EQ_INT(bridge.set_particles(empty, nullptr, 0.1), INSITU_ERR_INVALID_ARGUMENT);
    cloud c;
    vtkNew<vtkPolyData> poly = make_poly(c, true);
    CHECK_EQ_INT(bridge.set_particles(poly, nullptr, 0.0), INSITU_ERR_INVALID_ARGUMENT);
    printf("no radius: %s\n", bridge.last_error());
    CHECK_EQ_INT(bridge.set_particles(poly, "radius", 0, {"missing"}), INSITU_ERR_INVALID_ARGUMENT);
    // insitu's own error comes back through the bridge: a step with no grid set.
    CHECK_EQ_INT(bridge.set_particles(poly, "radius"), INSITU_OK);
    CHECK_EQ_INT(bridge.step(0, 0.0), INSITU_ERR_CALL_ORDER);
    printf("step without a grid: %s\n", bridge.last_error());
    CHECK(bridge.last_error()[0] != 0);
    insitu_destroy(&ctx);
    insitu::vtk::Bridge none(nullptr);
    CHECK_EQ_INT(none.set_grid(img), INSITU_ERR_INVALID_ARGUMENT);
    CHECK_EQ_INT(none.step(0, 0), INSITU_ERR_INVALID_ARGUMENT);
}

CHECK_MAIN({"image_point_float", image_point_float}, {"image_cell_uint8", image_cell_uint8},
           {"bad_inputs", bad_inputs})
