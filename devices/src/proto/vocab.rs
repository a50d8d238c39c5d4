//! The vocabs of YARP's control-board protocol (YARP 3.5, `ControlBoardVocabs.h` and the
//! interface headers), by the name of what they mean.

use yarp_lite::Vocab;

macro_rules! vocabs {
    ($($(#[$doc:meta])* $name:ident = $text:literal;)*) => {
        $($(#[$doc])* pub const $name: Vocab = Vocab::new($text);)*
    };
}

vocabs! {
    /// A getter.
    GET = "get";
    /// A setter.
    SET = "set";
    /// The first item of a getter's reply.
    IS = "is";
    /// Success.
    OK = "ok";
    /// Failure.
    FAIL = "fail";
    /// Precedes a reply's stamp.
    TIMESTAMP = "tsta";
    /// The protocol version.
    PROTOCOL = "prot";
    /// Number of axes.
    AXES = "axes";
    /// One encoder / all encoders.
    ENCODER = "enc";
    /// All encoders.
    ENCODERS = "encs";
    /// One encoder speed.
    ENCODER_SPEED = "esp";
    /// All encoder speeds.
    ENCODER_SPEEDS = "esps";
    /// One encoder acceleration.
    ENCODER_ACC = "eac";
    /// All encoder accelerations.
    ENCODER_ACCS = "eacs";
    /// The control-mode interface.
    ICONTROLMODE = "icmd";
    /// One joint's control mode.
    CM_MODE = "cmod";
    /// A group's control modes.
    CM_MODE_GROUP = "cmog";
    /// All control modes.
    CM_MODES = "cmds";
    /// Idle.
    CM_IDLE = "idl";
    /// Force idle (accepted by servers as a request to go idle).
    CM_FORCE_IDLE = "fidl";
    /// Torque.
    CM_TORQUE = "torq";
    /// Position.
    CM_POSITION = "pos";
    /// Position direct.
    CM_POSITION_DIRECT = "posd";
    /// Velocity.
    CM_VELOCITY = "vel";
    /// Current.
    CM_CURRENT = "icur";
    /// PWM.
    CM_PWM = "ipwm";
    /// Mixed position/velocity.
    CM_MIXED = "mix";
    /// Hardware fault.
    CM_HW_FAULT = "hwfa";
    /// Calibrating.
    CM_CALIBRATING = "cal";
    /// Calibration done.
    CM_CALIB_DONE = "cald";
    /// Not configured.
    CM_NOT_CONFIGURED = "cfgn";
    /// Configured.
    CM_CONFIGURED = "cfgy";
    /// Unknown.
    CM_UNKNOWN = "unkw";
    /// The torque interface (and the torque-mode vocab).
    TORQUE = "torq";
    /// One reference.
    REF = "ref";
    /// All references.
    REFS = "refs";
    /// A group's references.
    REFG = "refg";
    /// One measured torque.
    TRQ = "trq";
    /// All measured torques.
    TRQS = "trqs";
    /// One torque range.
    RANGE = "rng";
    /// All torque ranges.
    RANGES = "rngs";
    /// Motor torque parameters `(bemf bemf_scale ktau ktau_scale)`.
    MOTOR_PARAMS = "mtps";
    /// All joints to torque mode (legacy).
    TORQUE_MODE = "trqd";
    /// Streamed torque, one joint.
    TORQUES_DIRECT = "dtq";
    /// Streamed torques, all joints.
    TORQUES_DIRECTS = "dtqs";
    /// Streamed torques, a group.
    TORQUES_DIRECT_GROUP = "dtqg";
    /// Position move, one joint.
    POSITION_MOVE = "pos";
    /// Position moves, all joints.
    POSITION_MOVES = "poss";
    /// Position moves, a group.
    POSITION_MOVE_GROUP = "posg";
    /// Relative move, one joint.
    RELATIVE_MOVE = "rel";
    /// Relative moves, all joints.
    RELATIVE_MOVES = "rels";
    /// Reference speed, one joint.
    REF_SPEED = "vel";
    /// Reference speeds, all joints.
    REF_SPEEDS = "vels";
    /// Reference speeds, a group.
    REF_SPEED_GROUP = "velg";
    /// Reference acceleration, one joint.
    REF_ACC = "acc";
    /// Reference accelerations, all joints.
    REF_ACCS = "accs";
    /// Stop, one joint.
    STOP = "sto";
    /// Stop, all joints.
    STOPS = "stos";
    /// Stop, a group.
    STOP_GROUP = "stog";
    /// Motion done, one joint.
    MOTION_DONE = "don";
    /// Motion done, all joints.
    MOTION_DONES = "dons";
    /// Motion done, a group.
    MOTION_DONE_GROUP = "dong";
    /// Position direct, one joint.
    POSITION_DIRECT = "dpo";
    /// Position direct, all joints.
    POSITION_DIRECTS = "dpos";
    /// Position direct, a group.
    POSITION_DIRECT_GROUP = "dpog";
    /// Velocity move, one joint.
    VELOCITY_MOVE = "vmo";
    /// Velocity moves, all joints.
    VELOCITY_MOVES = "vmos";
    /// Velocity moves, a group.
    VELOCITY_MOVE_GROUP = "vmog";
    /// Position limits.
    LIMITS = "llim";
    /// Velocity limits.
    VEL_LIMITS = "vlim";
    /// The PID interface.
    PID = "pid";
    /// All PIDs.
    PIDS = "pids";
    /// Position PID type.
    PIDTYPE_POSITION = "pos";
    /// Velocity PID type.
    PIDTYPE_VELOCITY = "vel";
    /// Torque PID type.
    PIDTYPE_TORQUE = "trq";
    /// Current PID type.
    PIDTYPE_CURRENT = "cur";
    /// A PID's offset.
    OFFSET = "off";
    /// A loop's error (one joint).
    ERR = "err";
    /// The loops' errors (all joints).
    ERRS = "errs";
    /// A loop's output (one joint).
    OUTPUT = "out";
    /// The loops' outputs (all joints).
    OUTPUTS = "outs";
    /// A loop's error limit (one joint).
    LIM = "lim";
    /// The loops' error limits (all joints).
    LIMS = "lims";
    /// Enable a loop / is it enabled.
    ENABLE = "ena";
    /// Disable a loop.
    DISABLE = "dis";
    /// Reset a loop.
    RESET = "res";
    /// The interaction-mode interface.
    INTERACTION = "intm";
    /// One joint's interaction mode.
    IM_MODE = "mode";
    /// A group's interaction modes.
    IM_MODE_GROUP = "modg";
    /// All interaction modes.
    IM_MODES = "mods";
    /// Stiff interaction.
    IM_STIFF = "stif";
    /// Compliant interaction (joint impedance).
    IM_COMPLIANT = "comp";
    /// Unknown interaction mode.
    IM_UNKNOWN = "unkn";
    /// The impedance interface.
    IMPEDANCE = "iimp";
    /// Impedance parameters `(stiffness damping)`.
    IMP_PARAM = "ipr";
    /// Impedance offset `(offset)`.
    IMP_OFFSET = "iof";
    /// An axis name.
    INFO_NAME = "name";
    /// A joint type.
    INFO_TYPE = "type";
    /// Revolute joint.
    JOINT_REVOLUTE = "atrv";
    /// Prismatic joint.
    JOINT_PRISMATIC = "atpr";
    /// Number of motors.
    MOTORS_NUMBER = "mtnm";
    /// The answer of a oneway thrift call asked for a reply.
    DONE = "done";
    /// Relative moves, every joint.
    RELATIVE_MOVE_GROUP = "relg";
    /// Motor encoders: one, all, speeds and accelerations, and their number.
    MOTOR_ENCODER = "mnc";
    /// All motor encoders.
    MOTOR_ENCODERS = "mncs";
    /// One motor encoder's speed.
    MOTOR_ENCODER_SPEED = "msp";
    /// Every motor encoder's speed.
    MOTOR_ENCODER_SPEEDS = "msps";
    /// One motor encoder's acceleration.
    MOTOR_ENCODER_ACC = "mac";
    /// Every motor encoder's acceleration.
    MOTOR_ENCODER_ACCS = "macs";
    /// The number of motor encoders.
    MOTOR_ENCODERS_NUMBER = "mnum";
    /// A motor's gearbox ratio.
    GEARBOX_RATIO = "gbxr";
    /// IRemoteVariables.
    REMOTE_VARIABLES = "ivar";
    /// Ours, not YARP's: `[set] [wdog] 1|0` asks for the streaming watchdog, `[get] [wdog]`
    /// says whether the client is watched as streaming.
    WATCHDOG = "wdog";
}
