/* Feedthrough: every output equals its input, for every variable type of the FMI
 * version: FMI 2 Real (continuous and discrete), Integer, Boolean, String, Enumeration;
 * FMI 3 also Float32, Int8 .. UInt64 and Binary. Discrete inputs change only at events
 * (Model Exchange) or between steps (Co-Simulation); the glue refuses them elsewhere. */
#include <stddef.h>
#include <string.h>

#include "testmodel.h"

struct ModelData {
    double f64_c_in, f64_c_out, f64_d_in, f64_d_out;
    float f32_c_in, f32_c_out, f32_d_in, f32_d_out;
    int8_t i8_in, i8_out;
    uint8_t u8_in, u8_out;
    int16_t i16_in, i16_out;
    uint16_t u16_in, u16_out;
    int32_t i32_in, i32_out;
    uint32_t u32_in, u32_out;
    int64_t i64_in, i64_out;
    uint64_t u64_in, u64_out;
    bool b_in, b_out;
    StringValue s_in, s_out;
    BinaryValue bin_in, bin_out;
    int64_t e_in, e_out;
};

#define IN(n, vr, t, va, f) { n, vr, t, CA_INPUT, va, offsetof(ModelData, f), 1 }
#define OUT(n, vr, t, va, f) { n, vr, t, CA_OUTPUT, va, offsetof(ModelData, f), 1 }
#define D VA_DISCRETE
#define C VA_CONTINUOUS
static const VarInfo vars[] = {
    { "time", 0, TY_FLOAT64, CA_INDEPENDENT, VA_CONTINUOUS, 0, 1 },
#if FMI_VERSION == 2
    IN("Float64_continuous_input", 1, TY_FLOAT64, C, f64_c_in),
    OUT("Float64_continuous_output", 2, TY_FLOAT64, C, f64_c_out),
    IN("Float64_discrete_input", 3, TY_FLOAT64, D, f64_d_in),
    OUT("Float64_discrete_output", 4, TY_FLOAT64, D, f64_d_out),
    IN("Int32_input", 5, TY_INT32, D, i32_in), OUT("Int32_output", 6, TY_INT32, D, i32_out),
    IN("Boolean_input", 7, TY_BOOLEAN, D, b_in), OUT("Boolean_output", 8, TY_BOOLEAN, D, b_out),
    IN("String_input", 9, TY_STRING, D, s_in), OUT("String_output", 10, TY_STRING, D, s_out),
    IN("Enumeration_input", 11, TY_ENUMERATION, D, e_in), OUT("Enumeration_output", 12, TY_ENUMERATION, D, e_out),
#else
    IN("Float32_continuous_input", 1, TY_FLOAT32, C, f32_c_in),
    OUT("Float32_continuous_output", 2, TY_FLOAT32, C, f32_c_out),
    IN("Float32_discrete_input", 3, TY_FLOAT32, D, f32_d_in),
    OUT("Float32_discrete_output", 4, TY_FLOAT32, D, f32_d_out),
    IN("Float64_continuous_input", 5, TY_FLOAT64, C, f64_c_in),
    OUT("Float64_continuous_output", 6, TY_FLOAT64, C, f64_c_out),
    IN("Float64_discrete_input", 7, TY_FLOAT64, D, f64_d_in),
    OUT("Float64_discrete_output", 8, TY_FLOAT64, D, f64_d_out),
    IN("Int8_input", 9, TY_INT8, D, i8_in), OUT("Int8_output", 10, TY_INT8, D, i8_out),
    IN("UInt8_input", 11, TY_UINT8, D, u8_in), OUT("UInt8_output", 12, TY_UINT8, D, u8_out),
    IN("Int16_input", 13, TY_INT16, D, i16_in), OUT("Int16_output", 14, TY_INT16, D, i16_out),
    IN("UInt16_input", 15, TY_UINT16, D, u16_in), OUT("UInt16_output", 16, TY_UINT16, D, u16_out),
    IN("Int32_input", 17, TY_INT32, D, i32_in), OUT("Int32_output", 18, TY_INT32, D, i32_out),
    IN("UInt32_input", 19, TY_UINT32, D, u32_in), OUT("UInt32_output", 20, TY_UINT32, D, u32_out),
    IN("Int64_input", 21, TY_INT64, D, i64_in), OUT("Int64_output", 22, TY_INT64, D, i64_out),
    IN("UInt64_input", 23, TY_UINT64, D, u64_in), OUT("UInt64_output", 24, TY_UINT64, D, u64_out),
    IN("Boolean_input", 25, TY_BOOLEAN, D, b_in), OUT("Boolean_output", 26, TY_BOOLEAN, D, b_out),
    IN("String_input", 27, TY_STRING, D, s_in), OUT("String_output", 28, TY_STRING, D, s_out),
    IN("Binary_input", 29, TY_BINARY, D, bin_in), OUT("Binary_output", 30, TY_BINARY, D, bin_out),
    IN("Enumeration_input", 31, TY_ENUMERATION, D, e_in), OUT("Enumeration_output", 32, TY_ENUMERATION, D, e_out),
#endif
};

static void start(ModelData *d) {
    strcpy(d->s_in.text, "text");
    d->bin_in.size = 2;
    d->bin_in.data[0] = 0x0f;
    d->bin_in.data[1] = 0xf0;
    d->e_in = 1;
}

static void evaluate(Instance *m) {
    ModelData *d = m->d;
    d->f64_c_out = d->f64_c_in;
    d->f64_d_out = d->f64_d_in;
    d->f32_c_out = d->f32_c_in;
    d->f32_d_out = d->f32_d_in;
    d->i8_out = d->i8_in;
    d->u8_out = d->u8_in;
    d->i16_out = d->i16_in;
    d->u16_out = d->u16_in;
    d->i32_out = d->i32_in;
    d->u32_out = d->u32_in;
    d->i64_out = d->i64_in;
    d->u64_out = d->u64_in;
    d->b_out = d->b_in;
    d->s_out = d->s_in;
    d->bin_out = d->bin_in;
    d->e_out = d->e_in;
}

const ModelInfo MODEL = {
    .vars = vars, .n_vars = sizeof vars / sizeof vars[0], .data_size = sizeof(ModelData),
    .cs_method = CS_EULER, .cs_step = 1.0,
    .start = start, .evaluate = evaluate,
};
