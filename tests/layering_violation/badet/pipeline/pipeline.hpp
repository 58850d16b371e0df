// Stands for the pipeline layer in the layering check's negative test.
#pragma once
