/* testing.c -- hooks for tests and benchmarks (testing.h): fault injection, and the context
 * behind a renderer. The library itself never sets a fault. */
#include "testing.h"
#include "context_int.h"
#include "writer.h"

static _Thread_local insitu__fault fault_injected;

void insitu__set_fault(insitu__fault f)
{
    fault_injected = f;
}

insitu__fault insitu__fault_now(void)
{
    return fault_injected;
}

const insitu__renderer *insitu__context_renderer(const insitu_context *ctx)
{
    return ctx ? ctx->renderer : NULL;
}

static _Thread_local uint64_t budget_override;

void insitu__set_memory_budget(uint64_t bytes)
{
    budget_override = bytes;
}

uint64_t insitu__memory_budget_override(void)
{
    return budget_override;
}

bool insitu__context_writer_drain(insitu_context *ctx)
{
    if (!ctx || !ctx->writer)
        return false;
    insitu__writer_drain(ctx->writer);
    return true;
}

bool insitu__context_writer_totals(insitu_context *ctx, double *ms, long *frames)
{
    if (!ctx || !ctx->writer)
        return false;
    insitu__writer_totals(ctx->writer, ms, frames);
    return true;
}
