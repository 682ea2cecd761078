/* The paper's robot (docs/model.md) as the firmware uses it for the IOL term and the
 * state limits. Units SI. Arms are identical; centres of mass at link midpoints. */
#ifndef BD_ROBOT_PARAMS_H
#define BD_ROBOT_PARAMS_H

#define BD_ROBOT_ARM_LENGTH 0.3098
#define BD_ROBOT_ARM_MASS 0.384
#define BD_ROBOT_ARM_INERTIA 0.001694
#define BD_ROBOT_BODY_LENGTH 0.08182
#define BD_ROBOT_BODY_MASS 2.111
#define BD_ROBOT_BODY_INERTIA 0.01712
#define BD_ROBOT_GRAVITY 9.81

#endif
