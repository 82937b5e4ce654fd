"""The IMU-on-CAN wire contract (``contract``: the DBC beside it, constants, the sample, the
reference encoder), the fast codec compiled from it (``codec``), the consumer's frame assembler
(``assembler``) and the bus-load arithmetic (``busload``)."""

from archytas.contracts.imu_can.assembler import (  # noqa: F401
    ImuCanDecoder,
)
from archytas.contracts.imu_can.busload import (  # noqa: F401
    WORST_CASE_FRAME_BITS,
    bus_load,
    can_frame_bits,
)
from archytas.contracts.imu_can.codec import (  # noqa: F401
    DECODE_FIELDS,
    ImuFrameEncoder,
    messages_of,
)
from archytas.contracts.imu_can.contract import (  # noqa: F401
    ACCEL_LSB_MPS2,
    ACCEL_MAX_MPS2,
    ANGLE_LSB_RAD,
    BITRATE_BPS,
    COUNTER_MODULUS,
    DBC_PATH,
    FRAME_IDS,
    FRAMES_PER_SAMPLE,
    GRADE_CODES,
    GRADE_NAMES,
    HEADING_SIGMA_LSB_RAD,
    ID_ACCEL_RATE_Z,
    ID_ACCEL_XY,
    ID_HEADING,
    ID_INCL,
    ID_RATE_XY,
    ID_STATUS,
    ID_TIME,
    RATE_LSB_RADPS,
    RATE_MAX_RADPS,
    TEMPERATURE_LSB_C,
    TIME_JUMP_CONFIRM_S,
    TIME_LSB_S,
    US_PER_WEEK,
    WEEK_MODULUS,
    ImuWireSample,
    Vec3,
    crc8_j1850,
    encode_sample,
    frame_crc,
    load_db,
    split_gps_seconds,
    wrap_heading_rad,
)
